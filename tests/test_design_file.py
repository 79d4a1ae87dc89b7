"""verify.driver.design_file: structure of design files, variants and grids."""

import pytest

from verify.driver import design_file as df

BASE = """
title = "t"
[plant]
robot = "arm2"
[law]
family = "pid"
rate_hz = 1000.0
[law.options]
omega = 20.0
[scenario]
kind = "joint_tracking"
[codegen]
prefix = "toy"
"""


def _write(tmp_path, text, name="d.toml"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_a_good_file_loads(tmp_path):
    cfg = df.load(_write(tmp_path, BASE))
    assert cfg["law"]["options"] == {"omega": 20.0}
    assert df.variants(cfg, "d.toml") == []


@pytest.mark.parametrize("old, new, words", [
    ('rate_hz = 1000.0', 'rate_hz = 1e9', "rate_hz"),
    ('rate_hz = 1000.0', 'rate_hz = "abc"', "not a number"),
    ('rate_hz = 1000.0', 'rate_hz = inf', "not finite"),
    ('rate_hz = 1000.0', 'rate_hz = true', "not a number"),
    ('rate_hz = 1000.0', '', "needs rate_hz"),
    ('prefix = "toy"', 'prefix = "Toy-1"', "C identifier"),
    ('prefix = "toy"', 'prefix = "toy"\ntarget = "false"', "true or false"),
    ('robot = "arm2"', 'robot = "arm2"\nurdf = "x.urdf"', "exactly one of"),
    ('[scenario]\nkind = "joint_tracking"', '[scenario]\nduration = 1.0', "[scenario] needs kind"),
    ('title = "t"', 'title = "t"\ntitel = "u"', "unknown key(s) ['titel']"),
    ('family = "pid"', 'family = "pid"\noptions2 = 1', "unknown key(s) ['options2'] in [law]"),
])
def test_structural_errors_name_file_table_and_key(tmp_path, old, new, words):
    assert old in BASE
    p = _write(tmp_path, BASE.replace(old, new))
    with pytest.raises(df.DesignFileError) as exc:
        df.load(p)
    assert words in str(exc.value) and str(p) in str(exc.value)


def test_compare_with_is_a_name_or_a_list_of_distinct_names(tmp_path):
    assert df.load(_write(tmp_path, 'compare_with = ["a", "b"]\n' + BASE))["compare_with"] == ["a", "b"]
    for bad in ('[]', '["a", "a"]', '["a", 1]', '[""]'):
        with pytest.raises(df.DesignFileError, match="compare_with must be a design name or a list"):
            df.load(_write(tmp_path, f"compare_with = {bad}\n" + BASE))
    with pytest.raises(df.DesignFileError, match="compare_with"):
        df.load(_write(tmp_path, "compare_with = 3\n" + BASE))


def test_not_utf8_and_not_toml(tmp_path):
    p = tmp_path / "latin1.toml"
    p.write_bytes(BASE.replace('"t"', '"caf\xe9"').encode("latin-1"))
    with pytest.raises(df.DesignFileError, match="not UTF-8"):
        df.load(p)
    with pytest.raises(df.DesignFileError, match="malformed TOML"):
        df.load(_write(tmp_path, BASE + "\n[law\n"))
    with pytest.raises(FileNotFoundError):
        df.load(tmp_path / "missing.toml")


def test_variants_are_rows_times_grid(tmp_path):
    text = BASE + """
[[variants]]
name = "A"
law.options = { omega = 10.0 }
paper = { overshoot_pct = 5.0 }
[[variants]]
name = "B"
[variant_grid]
name = "search"
"law.rate_hz" = [500.0, 250.0]
"scenario.duration" = [1.0, 2.0, 3.0]
"""
    cfg = df.load(_write(tmp_path, text))
    vs = df.variants(cfg, "d.toml")
    assert len(vs) == 2 * (1 + 2 * 3)  # each row at the design's settings and at every grid point
    base = [v for v in vs if not v.grid]
    assert [v.name for v in base] == ["A", "B"] and not any(v.in_grid for v in base)
    assert base[0].cfg["law"]["rate_hz"] == 1000.0 and base[0].cfg["law"]["options"]["omega"] == 10.0
    a = [v for v in vs if v.name == "A" and v.grid]
    assert {v.cfg["law"]["options"]["omega"] for v in a} == {10.0}
    assert {v.cfg["law"]["options"]["omega"] for v in vs if v.name == "B"} == {20.0}  # the design's own
    assert {(v.cfg["law"]["rate_hz"], v.cfg["scenario"]["duration"]) for v in a} == {
        (r, d) for r in (500.0, 250.0) for d in (1.0, 2.0, 3.0)}
    assert a[0].paper == {"overshoot_pct": 5.0} and all(v.in_grid for v in vs if v.grid)
    assert all("variants" not in v.cfg and "variant_grid" not in v.cfg for v in vs)
    assert cfg["law"]["options"]["omega"] == 20.0  # the design itself is unchanged by the merge


@pytest.mark.parametrize("extra, words", [
    ('[[variants]]\nlaw.options = { omega = 1.0 }', "needs name"),
    ('[[variants]]\nname = "A"\ncodegen = { prefix = "x" }', "unknown key(s) ['codegen']"),
    ('[[variants]]\nname = "A"\n[[variants]]\nname = "A"', "unique"),
    ('[variant_grid]\nname = "g"\n"codegen.prefix" = ["a"]', "dotted path"),
    ('[variant_grid]\nname = "g"\n"law.rate_hz" = []', "non-empty list"),
    ('[variant_grid]\nname = "g"', "at least one"),
])
def test_bad_variants(tmp_path, extra, words):
    with pytest.raises(df.DesignFileError) as exc:
        df.load(_write(tmp_path, BASE + "\n" + extra + "\n"))
    assert words in str(exc.value)


def test_a_variant_is_validated_like_a_design(tmp_path):
    cfg = df.load(_write(tmp_path, BASE + '\n[[variants]]\nname = "fast"\nlaw = { rate_hz = 1e9 }\n'))
    with pytest.raises(df.DesignFileError, match="variant 'fast'.*rate_hz"):
        df.variants(cfg, "d.toml")


def test_deep_merge_does_not_alias():
    base = {"a": {"b": [1, 2], "c": 1}}
    out = df.deep_merge(base, {"a": {"c": 2}})
    out["a"]["b"].append(3)
    assert base == {"a": {"b": [1, 2], "c": 1}} and out["a"]["c"] == 2
