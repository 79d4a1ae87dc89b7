"""verify.closed_loop: the numpy wrapper, the per-step comparison and the C replays on all rows at once.

The batched C paths (``host_step_from_state(...).many``,
``host_certificate(...).many``) must give, bit for bit, what one call per
sample gives (they only round the inputs to float32 once for the whole run);
the per-step comparison must give the same figures through either path and
still fail on a wrong C step; the numpy wrapper keeps the generated
wrapper's semantics (non-finite input or output -> u_safe and the flag,
saturation flagged, z advanced only on a good step).
"""

import dataclasses

import numpy as np
import pytest

import codegen
from codegen.host import HostController
from verify.closed_loop import (STATUS_FAULT, STATUS_NONFINITE_INPUT, STATUS_OK, STATUS_SATURATED, NumpyController,
                                Trajectory, certificate_comparison, host_certificate, host_step_from_state,
                                per_step_comparison, simulate)
from verify.pipeline import prepare
from verify.tolerances import STEP_REL_F32

#: the designs tested: a law with internal state and a certificate (BLF) and one without a certificate (PID)
DESIGNS = ("biped6_blf", "biped6_pid")
#: rows replayed (seeded random states around the run's start)
N_ROWS = 300


@pytest.fixture(scope="module", params=DESIGNS)
def built(request, tmp_path_factory):
    """(stages, HostController) of one design, host build only."""
    st = prepare(f"designs/{request.param}.toml", duration=0.05)
    art = codegen.emit(st.law, tmp_path_factory.mktemp(request.param), prefix=st.cfg["codegen"]["prefix"],
                       target=False)
    return st, HostController(art)


def _rows(st, rng, n=N_ROWS):
    """Seeded (X, R, Z): states around x0, the scenario's references, z around z0 inside its range."""
    law = st.law
    X = st.scenario.x0 + 0.05 * rng.standard_normal((n, law.nx))
    R = st.scenario.references(np.arange(n) * law.period)
    width = np.where(np.isfinite(law.z_max - law.z_min), law.z_max - law.z_min, 1.0)
    Z = np.clip(law.z0 + 0.01 * width * rng.standard_normal((n, law.nz)), law.z_min, law.z_max)
    return X, R, Z


def _trajectory(law, X, R, Z, status=None):
    n = len(X)
    nan = np.full((n, 1), np.nan)
    return Trajectory(t=np.arange(n) * law.period, x=np.vstack([X, X[-1:]]), y=X, r=R, u=np.zeros((n, law.nu)),
                      status=np.zeros(n, int) if status is None else status, desired=nan, output=nan,
                      disturbance=nan, period=law.period, z=np.vstack([Z, Z[-1:]]))


def test_step_replay_on_all_rows_is_the_per_call_replay(built):
    """``many`` gives u and z_next of one ``__call__`` per row, bit for bit."""
    st, host = built
    X, R, Z = _rows(st, np.random.default_rng(3))
    f = host_step_from_state(host)
    U, Zn = f.many(X, R, Z)
    for k in range(len(X)):
        u, z = f(X[k], R[k], Z[k])
        assert np.array_equal(U[k], u) and np.array_equal(Zn[k], z)
    assert U.dtype == Zn.dtype == np.float64


def test_step_replay_refuses_rows_of_the_wrong_width(built):
    """Rows that are not nx (nr, nz) wide are refused, as a single call refuses them."""
    st, host = built
    X, R, Z = _rows(st, np.random.default_rng(4), n=3)
    with pytest.raises(ValueError, match="x rows must have"):
        host_step_from_state(host).many(X[:, :-1], R, Z)


def test_per_step_comparison_is_the_same_through_either_c_path(built):
    """The figures of the comparison (on a generated-C run) do not depend on whether the C step is replayed
    row by row or at once, and pass."""
    st, host = built
    law = st.law
    traj = simulate(st.scenario, host)
    f = host_step_from_state(host)
    batched = per_step_comparison(law, traj, f)
    per_call = per_step_comparison(law, traj, lambda x, r, z: f(x, r, z))
    assert np.array_equal(batched.pop("u_err"), per_call.pop("u_err")) and batched == per_call
    assert batched["samples"] == len(traj.t) > 0 and 0.0 < batched["max_rel_u"] <= STEP_REL_F32


def test_per_step_comparison_fails_a_wrong_c_step(built):
    """A C step 1 % off in u (a wrong gain) is seen through the batched path."""
    st, host = built
    law = st.law
    f = host_step_from_state(host)

    class Off:
        def __call__(self, x, r, z):
            u, zn = f(x, r, z)
            return 1.01 * u, zn

        def many(self, X, R, Z):
            U, Zn = f.many(X, R, Z)
            return 1.01 * U, Zn

    m = per_step_comparison(law, simulate(st.scenario, host), Off())
    assert m["max_rel_u"] > STEP_REL_F32


def test_certificate_replay_on_all_rows_is_the_per_call_replay(built):
    """``host_certificate(...).many`` gives the per-call margins bit for bit, and the comparison's figures."""
    st, host = built
    law = st.law
    if law.certificate is None:
        pytest.skip(f"{law.name} has no certificate")
    X, R, Z = _rows(st, np.random.default_rng(7))
    mon = host_certificate(host)
    m = mon.many(X, R, Z)
    assert np.array_equal(m, [host.certificate(X[k], R[k], Z[k]) for k in range(len(X))])
    traj = _trajectory(law, X, R, Z)
    assert certificate_comparison(law, traj, mon, status=False) == certificate_comparison(
        law, traj, host.certificate, status=False)


def test_numpy_wrapper_semantics(built):
    """Non-finite input -> u_safe and NONFINITE_INPUT; non-finite law output -> u_safe and FAULT (z held);
    saturation flagged and u clipped to the limits."""
    st, _ = built
    law = st.law
    X, R, _ = _rows(st, np.random.default_rng(8), n=2)
    c = NumpyController(law)
    z0 = c.z.copy()
    bad = X[0].copy()
    bad[0] = np.nan
    u, s = c.step(bad, R[0])
    assert s == STATUS_NONFINITE_INPUT and np.array_equal(u, law.u_safe) and np.array_equal(c.z, z0)
    u, s = c.step(X[0], R[0])
    u_raw, z_next = law.numpy_step(X[0], R[0], z0)
    assert np.array_equal(u, law.saturate(u_raw)) and np.array_equal(c.z, z_next)
    assert s == (STATUS_SATURATED if np.any(u != u_raw) else STATUS_OK)
    big = X[1].copy()
    big[:law.nu] += 50.0  # far from the reference: the law asks for more than the limits
    c.reset()
    u, s = c.step(big, R[1])
    assert s == STATUS_SATURATED and np.all(u <= law.u_max) and np.all(u >= law.u_min)
    assert np.array_equal(u, law.saturate(law.numpy_step(big, R[1], z0)[0]))
    faulty = NumpyController(dataclasses.replace(law, numpy_step=lambda x, r, z: (np.full(law.nu, np.inf), z + 1)))
    u, s = faulty.step(X[0], R[0])
    assert s == STATUS_FAULT and np.array_equal(u, law.u_safe) and np.array_equal(faulty.z, z0)
