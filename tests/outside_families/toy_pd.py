"""A joint PD law kept outside the package, for the tests of the pipeline's failure messages.

``u = -kp (q - q_d) - kv (v - v_d)`` per joint, or with ``push = true`` the
opposite sign on the position term (positive feedback: the loop runs away,
for the divergence test). With ``window`` set, the numpy twin also takes
the Cholesky factor of ``diag(1 - ((q - q_d) / window)^2)`` (a stand-in for
a law whose numerics need the state inside a region), which numpy refuses
with a LinAlgError once an error leaves the window: the test of a numpy
exception inside a build. With ``square_z = true`` the law carries one
internal state per joint that squares itself each sample from 10 (it
leaves float range after nine: the test of a run-away internal state).
Both implementations are a line each: this is a test fixture, not a law
from a paper.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from synth.law import Law, make_step, robot_signal_names
from synth.options import RATE_HZ, Option, Schema

OPTIONS = Schema(
    "law family 'toy_pd' (tests)",
    Option("kp", 100.0, "N m/rad", "position gain", low=0.0),
    Option("kv", 5.0, "N m s/rad", "velocity gain", low=0.0),
    Option("push", False, "-", "positive position feedback (a loop that runs away)", kind="bool"),
    Option("window", None, "rad", "the numpy twin's Cholesky window on q - q_d (None: none)", low=0.0, low_open=True),
    Option("square_z", False, "-", "an internal state per joint, z <- z^2 from 10 (a state that runs away)",
           kind="bool"),
    Option("u_limit", None, "N m", "|u| limit (default: the URDF effort limits)", low=0.0, low_open=True),
)


@dataclass(frozen=True, eq=False)
class ToyDesign:
    plant: object
    period: float
    options: dict

    def summary(self) -> dict:
        return {"family": "toy_pd", **{k: v for k, v in self.options.items()}}

    def report_lines(self) -> list:
        return ["### toy PD (a test fixture)"]


def design(plant, *, rate_hz, **options):
    return ToyDesign(plant=plant, period=1.0 / RATE_HZ.check(rate_hz), options=OPTIONS.validate(options))


def law(design):
    d, o = design, design.options
    n = d.plant.nq
    kp = -o["kp"] if o["push"] else o["kp"]
    kv, window = o["kv"], o["window"]
    nz = n if o["square_z"] else 0
    x, r, z = ca.SX.sym("x", 2 * n), ca.SX.sym("r", 3 * n), ca.SX.sym("z", nz)
    u = -kp * (x[:n] - r[:n]) - kv * (x[n:] - r[n:2 * n])

    def numpy_step(xv, rv, zv):
        e = np.asarray(xv[:n], float) - np.asarray(rv[:n], float)
        if window is not None:
            np.linalg.cholesky(np.diag(1.0 - (e / window) ** 2))
        zv = np.asarray(zv, float)
        return -kp * e - kv * (np.asarray(xv[n:], float) - np.asarray(rv[n:2 * n], float)), zv * zv

    limit = np.asarray(d.plant.tau_max, float) if o["u_limit"] is None else np.full(n, o["u_limit"])
    return Law(name="toy_pd", step=make_step("toy_pd", x, r, z, u, z * z if nz else ca.SX(0, 1)),
               numpy_step=numpy_step, z0=np.full(nz, 10.0),
               z_min=np.full(nz, -np.inf), z_max=np.full(nz, np.inf),  # unbounded on purpose: it runs away
               u_min=-limit, u_max=limit, period=d.period,
               **robot_signal_names(d.plant.joint_names), source="tests/outside_families/toy_pd.py (a fixture)")
