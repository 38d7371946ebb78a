"""Each stage of the compiled kernel against the same stage of the numpy reference.

The kernel runs one chunk stage by stage (``_load``, then :data:`STAGES` in order, as its
chunk loop does); before the stage under test, the work rows it reads from the stages before
are overwritten with the reference's values (the Sun, the on-times, the carry, the Hill frame),
so both sides start the stage from the same inputs. Only the orbit's per-spacecraft constants
(half-angle cos/sin, Kepler at the knots) stay the kernel's own: the reference keeps them
internal, and the first test checks the orbit they give at sample 0.

Tolerances (rtol, atol) are stated per quantity. Each is at least 2x (most 10x or more) the
largest difference measured on the three batches of :func:`case` (seeds 21, 22, 23; the kernel
without fused multiply-adds, FASTMATH empty; 2026-12-21), which are:
the prologue and the dump agree to a few ulp (Sun direction 2.7e-15, shadow distance 8.8e-7 m
of ~5e6 m, on-times 9e-16 s); a stage that integrates agrees to the rounding it accumulates
(the kernel's own increments, e.g. orbit angles by rotation and a once-per-window quaternion
norm): after the slew window attitude 3.6e-15, H_N 2.8e-14 N m s, u_last 1.1e-14 N m, charge
exactly, peak rate^2 7e-15 relative, sigma_old 1.6e-14; after the tail, wheel speeds 1.2e-11
rpm, energy 1.1e-14 relative; reward 4e-19. sigma_old is the sun-pointing error MRP
sigma = tan(theta / 4) k of the body Sun direction, which amplifies that direction's error eps
(~2 |dq| = 7e-15 from the attitude's) by (1 + t^2) / 4 + (1 + t^2)^2 / (4 (1 - t^2)), t = |sigma|:
2.3 at the batches' largest |sigma| = 0.8, 1.6e-14, as measured. With fused multiply-adds
(the kernel before issue 20) the same batches measured the same orders (sigma_old 3.2e-15,
Sun direction 6.7e-16, shadow distance 4.8e-7 m).
"""

from __future__ import annotations

import numpy as np
import pytest

from opsrl.tasks.leo import surrogate as sur
from opsrl.tasks.leo.params import LEOParams

sk = pytest.importorskip("opsrl.tasks.leo.surrogate_kernel")
CONSTS = sur.SurrogateConstants.load()
STAGES = ("sun_orbit", "dump_request", "slew", "settled_tail", "outcome")


def _batch(seed: int = 21, n: int = 24):
    """A state a few decisions into an episode (rates, momenta, dumps all non-trivial)."""
    p = LEOParams()
    rng = np.random.default_rng(seed)
    state = sur.initial_state([p.demonstration_ic()] + [p.sample(rng) for _ in range(n - 1)],
                              p, CONSTS)  # fmt: skip
    for _ in range(3):
        state, *_ = sur.step(state, rng.integers(0, 3, n), p, CONSTS, np)
    modes = np.arange(n) % 3  # every mode, every kind of spacecraft
    return p, state, modes


class _Ref:
    """The reference's stages on one state, each output kept."""

    def __init__(self, p, state, modes) -> None:
        self.seed: int | None = None
        self.ctx = sur.step_context(p, CONSTS)
        self.sci = modes == sur.SCIENCE
        self.so = sur.sun_orbit(state, self.ctx, p, np)
        self.dump = sur.dump_request(state, modes == sur.DESATURATION, self.ctx, p, CONSTS, np)
        self.slew = sur.slew(state, self.sci, self.so, self.dump, self.ctx, np)
        self.tail = sur.settled_tail(self.slew, self.sci, self.so, self.dump, self.ctx, CONSTS, np)
        self.out = sur.outcome(self.tail, self.sci, self.so, p, np)


def _put(w: np.ndarray, rows: tuple[int, ...], values) -> None:
    for r, v in zip(rows, values, strict=True):
        w[r, : len(v)] = v


def _put_carry(w: np.ndarray, c: sur.Carry) -> None:
    _put(w, (sk.R_Q0, sk.R_Q1, sk.R_Q2, sk.R_Q3), c.quat_bn)
    _put(w, (sk.R_WX, sk.R_WY, sk.R_WZ), c.omega_bn)
    _put(w, (sk.R_HX, sk.R_HY, sk.R_HZ), c.h_total_n)
    _put(
        w,
        (sk.R_CHG, sk.R_CHGMIN, sk.R_WMAX, sk.R_PEAK2, sk.R_PSUM, sk.R_COSP),
        (c.charge_wh, c.min_charge_wh, c.max_wheel, c.peak_rate2, c.energy_j, c.cos_prev),
    )
    _put(w, (sk.R_TSET, sk.R_DIST, sk.R_LIT), (c.t_settle, c.dist_prev, c.lit_s))
    _put(w, (sk.R_H0, sk.R_H1, sk.R_H2, sk.R_H3), c.hill_prev)
    _put(w, (sk.R_UL0, sk.R_UL1, sk.R_UL2), c.u_prev)


def _put_hill(w: np.ndarray, ref: _Ref, k: int) -> None:
    _put(w, (sk.R_H0, sk.R_H1, sk.R_H2, sk.R_H3), tuple(a[k] for a in ref.so.b_hn))
    _put(w, (sk.R_DIST,), (ref.so.dist[k],))


def _kernel_until(stage: str, p, state, modes, ref: _Ref) -> np.ndarray:
    """Work rows (N_ROWS, n) after ``stage``, the rows it reads taken from ``ref``."""
    n = len(state.time_s)
    assert n <= sk.CHUNK
    kin = sk._constants(p, CONSTS)
    w = np.zeros(sk.N_ROWS * sk.C)
    sk._load(sk.state_arrays(state, modes), w, 0, n)
    rows = w.reshape(sk.N_ROWS, sk.C)  # a view: writes reach the kernel's array
    for name in STAGES[: STAGES.index(stage) + 1]:
        if name == stage == "slew":
            _put(rows, (sk.R_SX, sk.R_SY, sk.R_SZ, sk.R_PMAX), (*ref.so.s_n, ref.so.p_max))
            _put(rows, (sk.R_ON0, sk.R_ON1, sk.R_ON2, sk.R_ON3), ref.dump.on_times_s)
        if name == stage == "settled_tail":
            _put_carry(rows, ref.slew)  # at the settling time (Hill frame, shadow, sunlit)
        if name == stage == "outcome":
            _put_carry(rows, ref.tail)
            _put_hill(rows, ref, -1)
        getattr(sk, name)(w, n, kin)
    return rows[:, :n]


def _close(got, want, rtol: float, atol: float, what: str) -> None:
    np.testing.assert_allclose(got, want, rtol=rtol, atol=atol, err_msg=what)


def _unit_quat(rows: np.ndarray) -> np.ndarray:
    q = rows[[sk.R_Q0, sk.R_Q1, sk.R_Q2, sk.R_Q3]]
    return q / np.linalg.norm(q, axis=0)


@pytest.fixture(scope="module", params=[21, 22, 23])
def case(request):
    p, state, modes = _batch(request.param)
    ref = _Ref(p, state, modes)
    ref.seed = request.param
    return p, state, modes, ref


def test_sun_orbit_stage(case) -> None:
    p, state, modes, ref = case
    rows = _kernel_until("sun_orbit", p, state, modes, ref)
    _close(rows[[sk.R_SX, sk.R_SY, sk.R_SZ]], np.stack(ref.so.s_n), 0, 1e-14, "sun direction")
    _close(rows[sk.R_PMAX], ref.so.p_max, 1e-14, 0, "panel power at normal incidence [W]")
    _close(rows[[sk.R_H0, sk.R_H1, sk.R_H2, sk.R_H3]], np.stack([a[0] for a in ref.so.b_hn]),
           0, 1e-13, "Hill quaternion at sample 0")  # fmt: skip
    _close(rows[sk.R_DIST], ref.so.dist[0], 0, 3e-6, "shadow distance [m]")
    _close(rows[[sk.R_ORX, sk.R_ORY, sk.R_ORZ]], np.stack([a[0] for a in ref.so.omega_rn_n]),
           0, 2e-16, "Hill frame rate [rad/s]")  # fmt: skip


def test_dump_request_stage(case) -> None:
    p, state, modes, ref = case
    rows = _kernel_until("dump_request", p, state, modes, ref)
    assert np.count_nonzero(ref.dump.total_nms) >= 4  # desaturating spacecraft above hs_min
    _close(rows[sk.R_DTOT], ref.dump.total_nms, 1e-13, 0, "delivered |Delta H| [N m s]")
    _close(rows[[sk.R_ON0, sk.R_ON1, sk.R_ON2, sk.R_ON3]], np.stack(ref.dump.on_times_s),
           0, 1e-14, "couple on-times [s]")  # fmt: skip


def test_slew_stage(case) -> None:
    p, state, modes, ref = case
    rows = _kernel_until("slew", p, state, modes, ref)
    c = ref.slew
    _close(_unit_quat(rows), np.stack(c.quat_bn), 0, 5e-14, "attitude")
    _close(rows[[sk.R_WX, sk.R_WY, sk.R_WZ]], np.stack(c.omega_bn), 0, 1e-14, "rate [rad/s]")
    _close(rows[[sk.R_HX, sk.R_HY, sk.R_HZ]], np.stack(c.h_total_n), 1e-13, 1e-12, "H_N [N m s]")
    _close(rows[sk.R_CHG], c.charge_wh, 1e-14, 0, "charge [W h]")
    _close(rows[sk.R_CHGMIN], c.min_charge_wh, 1e-14, 0, "min charge [W h]")
    _close(rows[sk.R_WMAX], c.max_wheel, 1e-13, 0, "max wheel speed [rad/s]")
    _close(rows[sk.R_PEAK2], c.peak_rate2, 1e-11, 1e-20, "peak rate^2")
    _close(rows[sk.R_PSUM], c.energy_j, 1e-12, 1e-9, "energy [J]")
    _close(rows[sk.R_COSP], c.cos_prev, 0, 1e-13, "panel-Sun cosine")
    _close(rows[sk.R_TSET], c.t_settle, 0, 0, "settling time [s]")
    _close(rows[sk.R_LIT], c.lit_s, 1e-13, 1e-12, "sunlit seconds")
    _close(rows[[sk.R_UL0, sk.R_UL1, sk.R_UL2]], np.stack(c.u_prev), 0, 5e-14, "u_last [N m]")
    _close(rows[[sk.R_SO0, sk.R_SO1, sk.R_SO2]], np.stack(c.sig_old), 0, 5e-14, "sigma_old")
    # the first batch has spacecraft that settle within the decision, and ones that never do
    assert (c.t_settle < 180.0).any()
    assert ref.seed != 21 or (c.t_settle == 180.0).any()


def test_settled_tail_stage(case) -> None:
    p, state, modes, ref = case
    rows = _kernel_until("settled_tail", p, state, modes, ref)
    c = ref.tail
    _close(_unit_quat(rows), np.stack(c.quat_bn), 0, 1e-13, "attitude")
    _close(rows[[sk.R_WX, sk.R_WY, sk.R_WZ]], np.stack(c.omega_bn), 0, 1e-15, "rate [rad/s]")
    _close(rows[[sk.R_HX, sk.R_HY, sk.R_HZ]], np.stack(c.h_total_n), 1e-14, 1e-13, "H_N [N m s]")
    _close(rows[[sk.R_WT0, sk.R_WT1, sk.R_WT2]], np.stack(c.wheel_rpm), 0, 5e-11,
           "wheel speeds [rpm]")  # fmt: skip
    _close(rows[sk.R_WMAX], c.max_wheel, 1e-13, 0, "max wheel speed [rpm]")
    _close(rows[sk.R_CHG], c.charge_wh, 1e-13, 0, "charge [W h]")
    _close(rows[sk.R_CHGMIN], c.min_charge_wh, 1e-13, 0, "min charge [W h]")
    _close(rows[sk.R_PSUM], c.energy_j, 1e-13, 1e-9, "energy [J]")
    _close(rows[sk.R_DIST], ref.so.dist[-1], 0, 5e-6, "shadow distance at the end [m]")


def test_outcome_stage(case) -> None:
    p, state, modes, ref = case
    rows = _kernel_until("outcome", p, state, modes, ref)
    sigma, reward, failure = ref.out
    _close(rows[[sk.R_SIG_END0, sk.R_SIG_END1, sk.R_SIG_END2]], np.stack(sigma), 0, 1e-15,
           "nadir error at the end")  # fmt: skip
    _close(rows[sk.R_REWARD], reward, 0, 1e-17, "reward")
    np.testing.assert_array_equal(rows[sk.R_FAILURE], failure)


def test_outcome_stage_sees_both_failures() -> None:
    import dataclasses

    p = LEOParams()
    demo = p.demonstration_ic()
    ics = [dataclasses.replace(demo, stored_charge_wh=0.2),
           dataclasses.replace(demo, wheel_speed_rpm=(3100.0, 0.0, 0.0)), demo]  # fmt: skip
    state, modes = sur.initial_state(ics, p, CONSTS), np.array([0, 0, 0])
    ref = _Ref(p, state, modes)
    assert ref.out[2].tolist() == [1, 2, 0]
    rows = _kernel_until("outcome", p, state, modes, ref)
    assert rows[sk.R_FAILURE].tolist() == [1, 2, 0]
    assert rows[sk.R_REWARD][:2].tolist() == [-1.0, -1.0]
