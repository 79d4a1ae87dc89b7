"""Progress bars: on a terminal for long runs only, never in logs."""

import io

from verify.loops import progress


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_quiet_off_a_terminal_and_for_short_runs(monkeypatch):
    monkeypatch.setattr("sys.stderr", io.StringIO())
    assert isinstance(progress.bar(10 * progress.MIN_SAMPLES, "x"), progress._Quiet)
    monkeypatch.setattr("sys.stderr", _Tty())
    assert isinstance(progress.bar(progress.MIN_SAMPLES - 1, "x"), progress._Quiet)
    monkeypatch.setenv(progress.ENV, "0")
    assert isinstance(progress.bar(10 * progress.MIN_SAMPLES, "x"), progress._Quiet)


def test_a_long_run_on_a_terminal_gets_a_bar(monkeypatch):
    from tqdm import tqdm

    tty = _Tty()
    monkeypatch.setattr("sys.stderr", tty)
    monkeypatch.delenv(progress.ENV, raising=False)
    b = progress.bar(progress.MIN_SAMPLES, "numpy loop")
    assert isinstance(b, tqdm)
    b.update(progress.MIN_SAMPLES)
    b.refresh()
    b.close()
    assert "numpy loop" in tty.getvalue()
