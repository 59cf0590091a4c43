"""Control law: LQR/observer design sanity, quantized closed loop, fixed vs float, no floats in
the fixed path, watchdog and input rejection.

The plant is a small synthetic discrete model with the drogue's state layout (two integrator
chains position -> velocity -> aerodynamic angle -> rate, driven by the two fin shafts), designed
here with python-control (dlqr, dlqe). Nothing in it comes from the code under test.
"""

from __future__ import annotations

import copy
import dataclasses
import dis
import inspect
import math
import types

import control
import numba
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flight_controller import allocation as allocation_module
from flight_controller import fixedpoint as fp
from flight_controller.law import fixed_law as fixed_law_module
from flight_controller.law import kernel as kernel_module
from flight_controller import watchdog as watchdog_module
from flight_controller.gains import FixedGroup, Gains, GroupSpec, quantize
from flight_controller.law import FixedCore, FixedLaw, FloatLaw, Mode, angle_diff, step_error_bound
from law_oracle import OracleCore
from drogue_hil.schema import ConfigError, build, parameter_table
from flight_controller.params import LawParams

DT_S = 0.01
TICK_NS = 10_000_000
STATES = ("y", "z", "v", "w", "alpha", "beta", "omega_z", "omega_y")
# name, measured state indices, rate (Hz), timeout (s), y_trim, y_dev_max, noise variance
GROUP_TABLE = (
    ("dgps", (0, 1), 20.0, 0.15, (0.3, 8.0), (5.0, 5.0), 1e-4),
    ("att", (4, 5), 100.0, 0.03, (0.05, 0.0), (0.5, 0.5), 1e-5),
    ("imu", (6, 7), 200.0, 0.03, (0.01, -0.02), (5.0, 5.0), 1e-4),
)
DUE_EVERY = {"dgps": 5, "att": 1, "imu": 1}  # ticks between samples at the 100 Hz loop
U_TRIM_DEG = (359.0, 2.0)  # trim straddles 0/360 deg, so commands wrap


def synthetic_plant() -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretization of the two coupled chains at DT_S."""
    a = np.zeros((8, 8))
    a[0, 2] = a[1, 3] = 1.0
    a[2, 2] = a[3, 3] = -0.5
    a[2, 5] = a[3, 4] = 8.0
    a[4, 4] = a[5, 5] = -2.0
    a[4, 7], a[5, 6] = 1.0, -1.0
    a[6, 5] = a[7, 4] = -20.0
    a[6, 6] = a[7, 7] = -3.0
    b = np.zeros((8, 2))
    b[6], b[7] = (20.0, -20.0), (20.0, 20.0)
    sysd = control.c2d(control.ss(a, b, np.eye(8), 0), DT_S)
    return np.asarray(sysd.A), np.asarray(sysd.B)


def design(q_diag=(100.0, 100.0, 1, 1, 1, 1, 0.1, 0.1)) -> Gains:
    """LQR by dlqr; steady-state sequential filter gains from the dlqe Riccati solution."""
    A, B = synthetic_plant()
    Q, R = np.diag(np.asarray(q_diag, dtype=float)), np.eye(2)
    K, _, _ = control.dlqr(A, B, Q, R)
    Cs = [np.eye(8)[list(idx)] for _, idx, *_ in GROUP_TABLE]
    RN = np.diag([row[6] for row in GROUP_TABLE for _ in range(2)])
    _, P, _ = control.dlqe(A, np.eye(8), np.vstack(Cs), 1e-4 * np.eye(8), RN)
    groups = []
    for (name, idx, rate, timeout, y_trim, y_max, var), C in zip(GROUP_TABLE, Cs):
        # Sequential measurement updates with independent noise equal the batch update.
        M = P @ C.T @ np.linalg.inv(C @ P @ C.T + var * np.eye(2))
        P = (np.eye(8) - M @ C) @ P
        groups.append(GroupSpec(name, tuple(STATES[i] for i in idx), ("-", "-"), rate, timeout,
                                np.array(y_trim), np.array(y_max), C, M))
    return Gains(
        dt_s=DT_S, state_names=STATES, state_units=("m", "m", "m/s", "m/s", "rad", "rad", "rad/s", "rad/s"),
        input_names=("delta_f", "delta_a"), x_trim=np.zeros(8),
        x_dev_max=np.array([5.0, 5.0, 10.0, 10.0, 0.5, 0.5, 5.0, 5.0]),
        u_trim_rad=np.radians(U_TRIM_DEG), A=A, B=B, K=K, groups=tuple(groups),
        failsafe_group="dgps", lqr_Q=Q, lqr_R=R, created_by="tests/test_controller_law.py",
    )


GAINS = design()
FIXED = quantize(GAINS)
PARAMS_TEST = LawParams(du_max_rad=1.0)


def measurements(gains: Gains, x: np.ndarray, tick: int, now_ns: int, skip=()) -> dict:
    """Samples due at ``tick`` for plant deviation ``x`` (raw: trim added)."""
    out = {}
    for g in gains.groups:
        if tick % DUE_EVERY[g.name] == 0 and g.name not in skip:
            out[g.name] = (now_ns, g.y_trim + g.C @ x)
    return out


def closed_loop_matrix(g: Gains, fused: tuple[str, ...]) -> np.ndarray:
    """[x; x_hat] one tick ahead when the groups ``fused`` are corrected (in order)."""
    n = g.n_states
    keep = np.eye(n)  # the estimate error is multiplied by prod (I - L_g C_g)
    for grp in g.groups:
        if grp.name in fused:
            keep = (np.eye(n) - grp.L @ grp.C) @ keep
    gain = np.eye(n) - keep  # plays the role of L C in the one-group formula
    bk = g.B @ g.K
    return np.block([[g.A, -bk], [gain @ g.A, g.A - bk - gain @ g.A]])


def spectral_radius(m: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(m))))


# ----------------------------------------------------------------------------- design sanity


@pytest.mark.parametrize("a, b, q, r", [(1.2, 0.5, 1.0, 0.1), (0.9, 2.0, 3.0, 1.0), (1.0, 0.01, 1e4, 1e-2)])
def test_scalar_dlqr_matches_closed_form_dare(a, b, q, r):
    # p = a^2 p - (a b p)^2 / (r + b^2 p) + q  <=>  b^2 p^2 + (r (1 - a^2) - q b^2) p - q r = 0
    c1 = r * (1 - a * a) - q * b * b
    p = (-c1 + math.sqrt(c1 * c1 + 4 * b * b * q * r)) / (2 * b * b)
    k = a * b * p / (r + b * b * p)
    K, S, E = control.dlqr(np.array([[a]]), np.array([[b]]), np.array([[q]]), np.array([[r]]))
    assert float(S[0, 0]) == pytest.approx(p, rel=1e-9)
    assert float(K[0, 0]) == pytest.approx(k, rel=1e-9)
    assert complex(E[0]).real == pytest.approx(a - b * k, rel=1e-9)
    assert abs(a - b * k) < 1


def test_sequential_filter_gains_compose_to_the_dlqe_estimator():
    A, _ = synthetic_plant()
    C = np.vstack([g.C for g in GAINS.groups])
    RN = np.diag([row[6] for row in GROUP_TABLE for _ in range(2)])
    L_pred, P, E = control.dlqe(A, np.eye(8), C, 1e-4 * np.eye(8), RN)
    M = P @ C.T @ np.linalg.inv(C @ P @ C.T + RN)  # filter (current-estimate) form
    np.testing.assert_allclose(A @ M, L_pred, rtol=1e-7, atol=1e-10)
    keep = np.eye(8)
    for g in GAINS.groups:
        keep = (np.eye(8) - g.L @ g.C) @ keep
    np.testing.assert_allclose(keep, np.eye(8) - M @ C, atol=1e-9)
    assert spectral_radius(keep @ A) == pytest.approx(max(abs(E)), rel=1e-7)


def test_quantized_closed_loop_is_stable_at_full_and_multi_rate():
    dq = FIXED.dequantize()
    everything = GAINS.group_names
    no_gps = tuple(n for n in everything if n != "dgps")
    for g in (GAINS, dq):
        assert spectral_radius(closed_loop_matrix(g, everything)) < 1
        # dgps at 20 Hz: one period of the periodic closed loop is 1 tick with, 4 without
        monodromy = np.linalg.matrix_power(closed_loop_matrix(g, no_gps), 4) @ closed_loop_matrix(g, everything)
        assert spectral_radius(monodromy) < 1
    rho_float = spectral_radius(closed_loop_matrix(GAINS, everything))
    rho_fixed = spectral_radius(closed_loop_matrix(dq, everything))
    assert abs(rho_fixed - rho_float) < 1e-6  # quantization moves the poles negligibly


def simulate(law, x0, ticks=600):
    A, B = synthetic_plant()
    u_trim = GAINS.u_trim_rad
    x, cmds = np.array(x0, dtype=float), []
    for k in range(ticks):
        now = k * TICK_NS
        cmd = law.step(now, measurements(GAINS, x, k, now))
        cmds.append(cmd)
        x = A @ x + B @ angle_diff(cmd.u_rad, u_trim)  # the plant sees the wrapped shaft angle
    return x, cmds


@pytest.mark.parametrize("make", [lambda: FixedLaw(FIXED, PARAMS_TEST), lambda: FloatLaw(GAINS, PARAMS_TEST)],
                         ids=["fixed", "float"])
def test_closed_loop_run_converges_within_limits(make):
    x0 = np.array([0.1, -0.06, 0.05, 0.0, 0.02, -0.01, 0.0, 0.0])
    x, cmds = simulate(make(), x0)
    assert np.max(np.abs(x)) < 1e-3 * np.max(np.abs(x0))
    assert all(c.mode is Mode.NORMAL for c in cmds)
    bam = np.array([c.u_bam for c in cmds])
    step = np.abs(fp.bam_diff(bam[1:], bam[:-1]))
    step_max = 400.0 * DT_S / 360.0 * 2**32  # 4 deg per tick
    assert step.max() <= step_max + 1
    assert step.max() > 0.99 * step_max  # the initial transient is rate limited
    dev = np.abs(fp.bam_diff(bam, fp.rad_to_bam(GAINS.u_trim_rad)))
    assert dev.max() <= PARAMS_TEST.du_max_rad / (2 * math.pi) * 2**32 + 1
    u_deg = np.degrees(np.array([c.u_rad for c in cmds]))
    assert u_deg.min() >= 0 and u_deg.max() < 360  # wrapped, although trim is at 359 deg


def test_fixed_and_float_closed_loops_stay_close():
    x0 = np.array([0.1, -0.06, 0.05, 0.0, 0.02, -0.01, 0.0, 0.0])
    _, fixed = simulate(FixedLaw(FIXED, PARAMS_TEST), x0, ticks=300)
    _, flt = simulate(FloatLaw(GAINS, PARAMS_TEST), x0, ticks=300)
    gap = np.abs(fp.bam_diff(np.array([c.u_bam for c in fixed]), np.array([c.u_bam for c in flt])))
    assert 0 < gap.max() < 1e-6 / (2 * math.pi) * 2**32  # different arithmetic, within 1 urad


# ----------------------------------------------------------------------------- fixed vs float

BOUND = step_error_bound(FIXED, PARAMS_TEST)
# Wide limits: small states then reach the linear part of the law (no clamp, no slew limit),
# where rounding shows in the command instead of being hidden by the limiters.
PARAMS_WIDE = LawParams(du_max_rad=1.5, slew_rate_dps=3600.0)
BOUNDS = {PARAMS_TEST: BOUND, PARAMS_WIDE: step_error_bound(FIXED, PARAMS_WIDE)}


def test_stated_error_bound_is_small():
    for bound in BOUNDS.values():
        assert np.all(bound.x_lsb < 10)  # a few lsb of the state format
        assert bound.u_rad < 5e-6  # micro-radians on the shaft command
        assert bound.u_bam == math.ceil(bound.u_rad / (2 * math.pi) * 2**32 + 0.5)


def _vector(data, bounds, scale=1.0):
    return np.array([data.draw(st.floats(-scale * b, scale * b)) for b in bounds])


@settings(max_examples=80, deadline=None)
@given(data=st.data(), params=st.sampled_from(list(BOUNDS)), scale=st.sampled_from([1e-3, 1e-2, 0.1, 0.9]))
def test_fixed_law_matches_float_law_within_stated_bound(data, params, scale):
    bound = BOUNDS[params]
    fixed, flt = FixedLaw(FIXED, params), FloatLaw(GAINS, params)
    x0 = _vector(data, GAINS.x_dev_max, scale)
    du0 = _vector(data, [params.du_max_rad] * 2, scale)
    fixed.set_state(x0, GAINS.u_trim_rad + du0)
    now = 0
    for _ in range(data.draw(st.integers(1, 12))):
        now += TICK_NS
        meas = {}
        for g in GAINS.groups:
            if data.draw(st.booleans()):
                age = data.draw(st.integers(0, 2 * round(g.timeout_s * 1e9)))
                meas[g.name] = (now - age, g.y_trim + _vector(data, g.y_dev_max, scale))
        if np.any(np.abs(fixed.x_hat) > GAINS.x_dev_max):
            break  # outside the envelope the bound does not claim anything
        flt.set_state(fixed.x_hat, fixed.u_rad)  # same starting point for this step
        cf, cx = flt.step(now, meas), fixed.step(now, meas)
        assert (cf.mode, cf.used, cf.stale, cf.rejected) == (cx.mode, cx.used, cx.stale, cx.rejected)
        assert np.all(np.abs(cx.x_hat - cf.x_hat) <= bound.x)
        assert np.all(np.abs(fp.bam_diff(cx.u_bam, cf.u_bam)) <= bound.u_bam)


def test_fixed_and_float_commands_differ_in_the_linear_regime():
    """Guard against a vacuous comparison: in the linear regime rounding is visible."""
    fixed, flt = FixedLaw(FIXED, PARAMS_WIDE), FloatLaw(GAINS, PARAMS_WIDE)
    rng = np.random.default_rng(7)
    gaps = []
    for k in range(1, 30):
        now = k * TICK_NS
        x = rng.uniform(-1, 1, 8) * 1e-2 * GAINS.x_dev_max
        fixed.set_state(x, GAINS.u_trim_rad)
        flt.set_state(fixed.x_hat, fixed.u_rad)
        meas = measurements(GAINS, x + rng.normal(0, 1e-3, 8), 0, now)
        gaps.append(int(np.max(np.abs(fp.bam_diff(fixed.step(now, meas).u_bam, flt.step(now, meas).u_bam)))))
    assert 0 < max(gaps) <= BOUNDS[PARAMS_WIDE].u_bam


# ----------------------------------------------------------------------------- no floating point


class FloatUsed(AssertionError):
    pass


def _check_no_float(obj, where="") -> None:
    if isinstance(obj, (float, complex, np.floating, np.complexfloating)):
        raise FloatUsed(f"float value {obj!r} {where}")
    if isinstance(obj, np.ndarray) and obj.dtype.kind in "fc":
        raise FloatUsed(f"float array {obj.dtype} {where}")
    if (isinstance(obj, np.dtype) and obj.kind in "fc") or any(obj is t for t in (float, np.float64, np.float32)):
        raise FloatUsed(f"float dtype {obj!r} {where}")
    if isinstance(obj, (list, tuple)):
        for item in obj:
            _check_no_float(item, where)
    if isinstance(obj, dict):
        for item in obj.values():
            _check_no_float(item, where)


class FloatTrap(np.ndarray):
    """An int array that fails the moment any numpy operation touches a float."""

    calls = 0

    def __array_ufunc__(self, ufunc, method, *inputs, out=None, **kwargs):
        FloatTrap.calls += 1
        _check_no_float((inputs, kwargs, out), f"in {ufunc.__name__}.{method}")
        plain = [np.asarray(a) if isinstance(a, FloatTrap) else a for a in inputs]
        if out is not None:
            kwargs["out"] = tuple(np.asarray(o) if isinstance(o, FloatTrap) else o for o in out)
        result = getattr(ufunc, method)(*plain, **kwargs)
        _check_no_float(result, f"from {ufunc.__name__}.{method}")
        return _trap(result)

    def __array_function__(self, func, types_, args, kwargs):
        FloatTrap.calls += 1
        _check_no_float((args, kwargs), f"in {func.__name__}")
        result = super().__array_function__(func, types_, args, kwargs)
        _check_no_float(result, f"from {func.__name__}")
        return _trap(result)

    def astype(self, dtype, *args, **kwargs):
        _check_no_float(np.dtype(dtype), "in astype")
        return super().astype(dtype, *args, **kwargs)


def _trap(obj):
    """``obj`` with every integer array inside it (attributes, dataclass fields) made a FloatTrap."""
    if isinstance(obj, np.ndarray):
        return obj.view(FloatTrap)
    if isinstance(obj, tuple) and hasattr(obj, "_fields"):
        return type(obj)(*(_trap(v) for v in obj))
    if isinstance(obj, (list, tuple)):
        return type(obj)(_trap(v) for v in obj)
    if isinstance(obj, dict):
        return {k: _trap(v) for k, v in obj.items()}
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        clone = copy.copy(obj)
        for f in dataclasses.fields(obj):
            object.__setattr__(clone, f.name, _trap(getattr(obj, f.name)))
        return clone
    return obj


def _floats_reachable(obj, path="core", seen=None) -> list[str]:
    """Paths of every float held by ``obj`` (attributes, fields, containers), recursively."""
    seen = set() if seen is None else seen
    if id(obj) in seen or isinstance(obj, (str, bytes, type, types.ModuleType, types.FunctionType)):
        return []
    seen.add(id(obj))
    try:
        _check_no_float(obj)
    except FloatUsed:
        if not isinstance(obj, (list, tuple, dict)):
            return [path]
    found = []
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            found += _floats_reachable(v, f"{path}[{i}]", seen)
    elif isinstance(obj, dict):
        for k, v in obj.items():
            found += _floats_reachable(v, f"{path}[{k!r}]", seen)
    elif hasattr(obj, "__dict__") or dataclasses.is_dataclass(obj):
        attrs = vars(obj) if hasattr(obj, "__dict__") else {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
        for k, v in attrs.items():
            found += _floats_reachable(v, f"{path}.{k}", seen)
    return found


FORBIDDEN_GLOBALS = {"float", "complex", "math"}
FORBIDDEN_ATTRS = {"lsb", "min", "max", "to_float", "float64", "float32", "floating", "pi", "tau",
                   "inf", "nan", "ldexp", "true_divide", "divide", "sqrt", "exp", "log"}
FORBIDDEN_BINARY = {"/", "/=", "**", "**="}


def _resolvable() -> dict[str, object]:
    """Names the fixed path may reach, resolved to the flight_controller code behind them."""
    table = {}
    for module in (fp, watchdog_module, fixed_law_module, kernel_module):
        for name, obj in vars(module).items():
            if inspect.isfunction(obj) and obj.__module__ == module.__name__:
                table[name] = obj
    for cls in (FixedCore, watchdog_module.Watchdog, fp.QFormat, fp.FixedMatrix, FixedGroup):
        for name, obj in vars(cls).items():
            if isinstance(obj, property):
                table[name] = obj.fget
            elif inspect.isfunction(obj):
                table[name] = obj
    return table


def float_operations(root) -> list[str]:
    """Float literals, true divisions, powers and float-valued names in ``root`` and in every
    flight_controller function it can reach by name (an over-approximation of its call graph)."""
    table, found, seen = _resolvable(), [], set()
    pending = [root.__code__]
    while pending:
        code = pending.pop()
        if code in seen:
            continue
        seen.add(code)
        where = f"{code.co_qualname}:"
        for ins in dis.get_instructions(code):
            if ins.opname == "LOAD_CONST" and isinstance(ins.argval, (float, complex)):
                found.append(f"{where}{ins.positions.lineno} float literal {ins.argval!r}")
            elif ins.opname == "LOAD_CONST" and isinstance(ins.argval, types.CodeType):
                pending.append(ins.argval)
            elif ins.opname == "BINARY_OP" and ins.argrepr in FORBIDDEN_BINARY:
                found.append(f"{where}{ins.positions.lineno} operator {ins.argrepr}")
            elif ins.opname in ("LOAD_GLOBAL", "LOAD_NAME") and ins.argval in FORBIDDEN_GLOBALS:
                found.append(f"{where}{ins.positions.lineno} uses {ins.argval}")
            elif ins.opname in ("LOAD_ATTR", "LOAD_METHOD") and ins.argval in FORBIDDEN_ATTRS:
                found.append(f"{where}{ins.positions.lineno} uses .{ins.argval}")
            if ins.opname in ("LOAD_GLOBAL", "LOAD_ATTR", "LOAD_METHOD") and ins.argval in table:
                pending.append(table[ins.argval].__code__)
    return found


def test_float_detectors_catch_floats():
    def halves(x):
        return x * 0.5

    def ratio(a, b):
        return a / b

    def resolution(fmt):
        return fmt.lsb

    def boundary(x):
        return fp.to_float(x, fp.BAM_DEVIATION_FORMAT)  # reaches a float function by name

    for bad in (halves, ratio, resolution, boundary):
        assert float_operations(bad), bad.__name__
    trap = np.arange(4, dtype=np.int64).view(FloatTrap)
    for op in (lambda: trap * 0.5, lambda: trap / 2, lambda: np.clip(trap, 0.0, 2),
               lambda: trap.astype(np.float64), lambda: np.where(trap > 1, trap, 1.5)):
        with pytest.raises(FloatUsed):
            op()
    assert _floats_reachable(FloatLaw(GAINS, PARAMS_TEST))  # the reference law is full of floats


def test_fixed_path_uses_no_floating_point():
    # 1. static: nothing reachable from the integer step has float literals, '/', '**' or
    #    float-valued names
    assert float_operations(FixedCore.step) == []
    # 2. state: the core holds no float anywhere (gains, formats, parameters, watchdog)
    core = FixedLaw(FIXED, PARAMS_TEST).core
    assert _floats_reachable(core) == []
    # 3. run time: every array in the core and in its inputs fails on any float operation, both
    #    on the compiled step and on the numpy toolkit oracle (where the trap sees the arithmetic;
    #    the compiled kernels' code is checked in test_compiled_kernels_use_no_floating_point)
    reference = OracleCore(FIXED, PARAMS_TEST)
    for c in (core, reference):
        for name, value in list(vars(c).items()):
            setattr(c, name, _trap(value))
    A, B = synthetic_plant()
    x = np.array([0.1, -0.06, 0.05, 0.0, 0.02, -0.01, 0.0, 0.0])
    modes = set()
    FloatTrap.calls = 0
    for k in range(40):
        now = k * TICK_NS
        # no position yet (FAILSAFE), then all groups (NORMAL), then no imu (DEGRADED)
        skip = ("dgps",) if k < 5 else ("imu",) if 15 <= k < 30 else ()
        raw = {name: (t, _trap(fp.quantize(y, g.y_fmt)))
               for g in FIXED.groups for name, (t, y) in measurements(GAINS, x, k, now, skip).items()
               if name == g.name}
        rc, rr = core.step(now, raw), reference.step(now, raw)
        _check_no_float((tuple(rc), tuple(rr)), "in the returned command")
        _assert_same(rc, rr)
        modes.add(rc.mode)
        x = A @ x + B @ angle_diff(fp.bam_to_rad(np.asarray(rc.u_bam)), GAINS.u_trim_rad)
    assert FloatTrap.calls > 1000  # the trap really sat in the arithmetic
    assert modes == {Mode.NORMAL, Mode.DEGRADED, Mode.FAILSAFE}


# ----------------------------------------------------------------------------- watchdog

LAWS = [pytest.param(lambda: FixedLaw(FIXED, PARAMS_TEST), id="fixed"),
        pytest.param(lambda: FloatLaw(GAINS, PARAMS_TEST), id="float")]


@pytest.mark.parametrize("make", LAWS)
def test_stale_groups_degrade_then_failsafe_holds_trim_then_recovers(make):
    law = make()
    # a steady offset in position and in the aerodynamic angles keeps the command off trim
    x = np.array([0.2, -0.1, 0, 0, 0.3, -0.3, 0, 0.0])
    trim_bam = fp.rad_to_bam(GAINS.u_trim_rad)
    assert law.step(0, {}).mode is Mode.FAILSAFE  # nothing received yet
    log = []
    for k in range(1, 200):
        now = k * TICK_NS
        skip = ("imu",) if 20 <= k < 40 else ()
        if 60 <= k < 150:
            skip = ("dgps",)
        log.append((k, law.step(now, measurements(GAINS, x, k, now, skip))))
    mode = {k: c.mode for k, c in log}
    cmd = dict(log)
    # imu (timeout 0.03 s) last sampled at tick 19: stale once older than 3 ticks
    assert mode[22] is Mode.NORMAL and mode[23] is Mode.DEGRADED
    assert cmd[26].stale == ("imu",) and cmd[26].used == ("att",)
    assert mode[39] is Mode.DEGRADED and mode[40] is Mode.NORMAL  # imu back
    # dgps (every 5 ticks, timeout 0.15 s) last sampled at tick 55
    assert mode[70] is Mode.NORMAL and mode[71] is Mode.DEGRADED
    failsafe_ticks = round(PARAMS_TEST.failsafe_timeout_s / DT_S)
    assert mode[55 + failsafe_ticks] is Mode.DEGRADED
    assert mode[55 + failsafe_ticks + 1] is Mode.FAILSAFE
    assert all(mode[k] is Mode.FAILSAFE for k in range(55 + failsafe_ticks + 1, 150))
    # in FAILSAFE the command returns to trim at the slew limit, then holds trim exactly
    failsafe = [cmd[k] for k in range(55 + failsafe_ticks + 1, 150)]
    gaps = [int(np.max(np.abs(fp.bam_diff(c.u_bam, trim_bam)))) for c in failsafe]
    step = 400.0 * DT_S / 360.0 * 2**32
    assert gaps[0] > 5 * step  # it was far from trim (a constant 0.2 m error saturates du)
    assert all(b <= max(a - step + 1, 0) for a, b in zip(gaps, gaps[1:]))
    assert all(a - b >= step - 1 for a, b in zip(gaps, gaps[1:]) if b > 0)
    assert gaps[-1] == 0
    # data returns: normal again at the first fresh dgps sample
    assert mode[150] is Mode.NORMAL and "dgps" in cmd[150].used


@pytest.mark.parametrize("make", LAWS)
@pytest.mark.parametrize("bad", ["nan", "inf", "out_of_bounds", "wrong_shape", "future", "float_stamp"])
def test_invalid_samples_are_rejected_and_leave_no_trace(make, bad):
    x = np.array([0.2, -0.1, 0.1, 0, 0.01, 0, 0, 0.0])
    reference, tested = make(), make()
    for k in range(6):
        now = k * TICK_NS
        meas = measurements(GAINS, x, k, now)
        reference.step(now, {n: v for n, v in meas.items() if n != "att"} if k == 5 else meas)
        if k == 5:
            t, y = meas["att"]
            y = y.copy()
            if bad == "nan":
                y[1] = np.nan
            elif bad == "inf":
                y[0] = -np.inf
            elif bad == "out_of_bounds":
                y[0] = GAINS.group("att").y_trim[0] + 1.01 * GAINS.group("att").y_dev_max[0]
            elif bad == "wrong_shape":
                y = np.append(y, 0.0)
            elif bad == "future":
                t = now + 1
            elif bad == "float_stamp":
                t = float(now)
            meas["att"] = (t, y)
        cmd = tested.step(now, meas)
    assert cmd.rejected == ("att",) and "att" not in cmd.used
    ref = reference.step(6 * TICK_NS, {})
    got = tested.step(6 * TICK_NS, {})
    np.testing.assert_array_equal(got.x_hat, ref.x_hat)
    np.testing.assert_array_equal(got.u_bam, ref.u_bam)


@pytest.mark.parametrize("make", LAWS)
def test_a_sample_is_fused_once(make):
    x = np.array([0.2, -0.1, 0.1, 0, 0.01, 0, 0, 0.0])
    once, twice = make(), make()
    sample = measurements(GAINS, x, 0, 0)
    once.step(0, sample)
    twice.step(0, sample)
    a = once.step(TICK_NS, {})
    b = twice.step(TICK_NS, sample)  # the same samples again: already used
    assert b.used == () and b.rejected == ()
    np.testing.assert_array_equal(a.x_hat, b.x_hat)


@pytest.mark.parametrize("make", LAWS)
def test_misuse_raises(make):
    law = make()
    law.step(5 * TICK_NS, {})
    with pytest.raises(ValueError, match="backwards"):
        law.step(4 * TICK_NS, {})
    with pytest.raises(ValueError, match="unknown measurement group"):
        law.step(6 * TICK_NS, {"gps": (0, np.zeros(2))})
    with pytest.raises(TypeError, match="nanoseconds"):
        law.step(7.0e7, {})


# ----------------------------------------------------------------------------- parameters


def test_parameter_table_and_validation():
    rows = parameter_table(LawParams)
    assert {p.name for p in rows} == {"du_max_rad", "allocation_du_max_rad", "slew_rate_dps", "failsafe_timeout_s"}
    defaults = LawParams()
    for p in rows:
        assert p.min <= p.default <= p.max and p.unit and p.doc
        assert getattr(defaults, p.name) == p.default
    assert {p.name: p for p in rows}["slew_rate_dps"].default == 400.0  # paper section 3.4
    with pytest.raises(ValueError, match=r"LawParams\.slew_rate_dps = 0\.0 deg/s: out of bounds \[1\.0, 3600\.0\]"):
        LawParams(slew_rate_dps=0.0)
    with pytest.raises(ValueError, match="du_max_rad.*must be finite"):
        LawParams(du_max_rad=float("nan"))
    with pytest.raises(ValueError, match="slew_rate_dps must be a number"):
        LawParams(slew_rate_dps="fast")
    with pytest.raises(ConfigError, match=r"scenario\.toml: law\.slew_rate: unknown key"):
        build(LawParams, {"slew_rate": 300.0}, "scenario.toml", "law.")
    from_table = build(LawParams, {"slew_rate_dps": 300}, "scenario.toml")
    assert from_table.slew_rate_dps == 300.0 and type(from_table.slew_rate_dps) is float
    assert type(LawParams(slew_rate_dps=300).slew_rate_dps) is float  # ints normalised on construction
    with pytest.raises(ValueError, match="shorter than the timeout"):
        FloatLaw(GAINS, LawParams(failsafe_timeout_s=0.1))  # dgps times out after 0.15 s


# ----------------------------------------------------------------------------- compiled core


def _twin_cores(fixed, params):
    """The compiled core and its numpy-toolkit oracle (tests/law_oracle.py)."""
    return FixedCore(fixed, params), OracleCore(fixed, params)


def _assert_same(a, b):
    assert (a.t_ns, a.mode, a.used, a.stale, a.rejected) == (b.t_ns, b.mode, b.used, b.stale, b.rejected)
    np.testing.assert_array_equal(a.x_raw, b.x_raw)
    np.testing.assert_array_equal(a.u_bam, b.u_bam)
    assert a.x_raw.dtype == b.x_raw.dtype == np.int64


def assert_compiled_core_matches_toolkit(data, fixed, n_states: int = 8) -> None:
    """Drive the compiled core and the toolkit oracle of ``fixed`` from one random raw state and
    ring angles through 1-6 ticks of random in-range measurements (hypothesis ``data``); every
    tick must agree bit for bit."""
    fast, ref = _twin_cores(fixed, LawParams())
    assert fast._gains.allocation.size == (0 if fixed.allocation is None else fixed.allocation.constants.size)
    xf = fixed.x_fmt
    x0 = np.array(data.draw(st.lists(st.integers(xf.raw_min, xf.raw_max), min_size=n_states, max_size=n_states)))
    u0 = np.array(data.draw(st.lists(st.integers(0, 2**32 - 1), min_size=2, max_size=2)))
    fast.set_state(x0, u0)
    ref.set_state(x0, u0)
    now = 0
    for _ in range(data.draw(st.integers(1, 6))):
        now += 10_000_000
        raw = {}
        for g in fixed.groups:
            if data.draw(st.booleans()):
                dev = data.draw(st.lists(st.integers(-int(g.y_dev_max.max()), int(g.y_dev_max.max())),
                                         min_size=len(g.y_trim), max_size=len(g.y_trim)))
                raw[g.name] = (now, g.y_trim + np.array(dev, dtype=np.int64))
        _assert_same(fast.step(now, raw), ref.step(now, raw))


@settings(max_examples=60, deadline=None)
@given(data=st.data(), params=st.sampled_from([PARAMS_TEST, PARAMS_WIDE]))
def test_compiled_core_is_bit_exact_with_the_toolkit_path(data, params):
    """The compiled tick against the oracle (the numpy toolkit algorithm), from random
    raw states anywhere in the formats (so state, innovation, command and clamp saturate) and
    random raw measurements anywhere in, and just outside, their formats."""
    fast, ref = _twin_cores(FIXED, params)
    xf = FIXED.x_fmt
    x0 = np.array(data.draw(st.lists(st.integers(xf.raw_min, xf.raw_max), min_size=8, max_size=8)))
    u0 = np.array(data.draw(st.lists(st.integers(0, 2**32 - 1), min_size=2, max_size=2)))
    fast.set_state(x0, u0)
    ref.set_state(x0, u0)
    now = 0
    for _ in range(data.draw(st.integers(1, 8))):
        now += TICK_NS
        raw = {}
        for g in FIXED.groups:
            if data.draw(st.booleans()):
                lo, hi = g.y_fmt.raw_min, g.y_fmt.raw_max
                near = st.integers(-1, 1).flatmap(lambda s, g=g: st.integers(-g.y_dev_max.max() - 2, g.y_dev_max.max() + 2))
                wide = st.integers(lo - 1, hi + 1)
                y = [data.draw(st.one_of(near.map(lambda d, t=int(t): t + d), wide)) for t in g.y_trim]
                age = data.draw(st.integers(0, 2 * g.timeout_ns))
                raw[g.name] = (now - age, np.array(y, dtype=np.int64))
        _assert_same(fast.step(now, raw), ref.step(now, raw))


def test_compiled_core_is_bit_exact_over_a_closed_loop_with_the_shipped_gains():
    gains = Gains.load("configs/gains/stabilization.toml")
    fixed = quantize(gains)
    fast, ref = _twin_cores(fixed, LawParams())
    rng = np.random.default_rng(3)
    saturated = 0
    for k in range(300):
        now = k * TICK_NS
        raw = {}
        for g, gs in zip(fixed.groups, gains.groups):
            scale = 0.02 if k < 200 else 3.0  # then far outside the envelope: everything saturates
            y = gs.y_trim + rng.uniform(-scale, scale, gs.y_trim.shape) * gs.y_dev_max
            raw[g.name] = (now, fp.quantize(y, g.y_fmt))
        a, b = fast.step(now, raw), ref.step(now, raw)
        _assert_same(a, b)
        saturated += int(np.any(np.abs(a.x_raw) >= fixed.x_fmt.raw_max))
    if k == 299:
        fast.set_state(np.full(gains.n_states, fixed.x_fmt.raw_max), fixed.u_trim_bam)
        ref.set_state(np.full(gains.n_states, fixed.x_fmt.raw_max), fixed.u_trim_bam)
        _assert_same(fast.step(400 * TICK_NS, {}), ref.step(400 * TICK_NS, {}))
        _assert_same(fast.step(401 * TICK_NS, {}), ref.step(401 * TICK_NS, {}))


def test_gains_whose_sums_overflow_int64_saturate_exactly_in_the_compiled_tick():
    """Row sums beyond int64 (8 products of two full words) saturate, as the toolkit's exact
    accumulator does, instead of wrapping: the kernel needs no fallback for any gains."""
    big = fp.FixedMatrix(np.full((8, 8), (1 << 31) - 1), fp.QFormat(0, 31))
    fixed = dataclasses.replace(FIXED, A=big)
    assert not kernel_module.accumulators_cannot_overflow(big, fixed.x_fmt)
    assert kernel_module.accumulators_cannot_overflow(FIXED.A, FIXED.x_fmt)
    xf = fixed.x_fmt
    for fill in (xf.raw_max, xf.raw_min, 0):
        fast, ref = _twin_cores(fixed, PARAMS_TEST)
        for core in (fast, ref):
            core.set_state(np.full(8, fill), fixed.u_trim_bam)
        a, b = fast.step(TICK_NS, {}), ref.step(TICK_NS, {})
        _assert_same(a, b)
        np.testing.assert_array_equal(a.x_raw, np.full(8, fill))  # saturated, not wrapped
    x0 = np.array([xf.raw_max, xf.raw_min] * 4)  # partial sums swing past int64 and back
    fast, ref = _twin_cores(fixed, PARAMS_TEST)
    for core in (fast, ref):
        core.set_state(x0, fixed.u_trim_bam)
    _assert_same(fast.step(TICK_NS, {}), ref.step(TICK_NS, {}))


def _integer_kernels():
    """Every compiled function of the integer core (kernel, watchdog and allocation modules)."""
    return [v for module in (kernel_module, watchdog_module, allocation_module) for v in vars(module).values()
            if hasattr(v, "py_func") and hasattr(v, "inspect_llvm")]


def _fresh_llvm(kernel, *args) -> list[str]:
    """LLVM IR of a private, uncached copy of ``kernel`` compiled for ``args`` (numba cannot
    inspect code it loaded from its disk cache, and cached callees are linked as object code,
    so every kernel is compiled and scanned on its own)."""
    fresh = numba.njit(cache=False)(kernel.py_func)
    fresh(*args)
    return list(fresh.inspect_llvm().values())


def _integer_leaves(numba_type):
    """The scalar and array-element types inside a numba argument type (tuples opened)."""
    if isinstance(numba_type, (numba.types.BaseTuple,)):
        return [leaf for t in numba_type.types for leaf in _integer_leaves(t)]
    return [getattr(numba_type, "dtype", numba_type)]


def test_compiled_kernels_use_no_floating_point():
    kernels = _integer_kernels()
    assert kernel_module.tick in kernels and kernel_module.step in kernels and len(kernels) >= 5
    assert watchdog_module.offer_kernel in kernels and watchdog_module.status_kernel in kernels
    core = FixedCore(FIXED, PARAMS_TEST)
    core.step(0, {})  # compiles the step for the argument types the core really passes
    for kernel in kernels:
        assert float_operations(kernel.py_func) == [], kernel.__name__
    assert kernel_module.step.signatures
    for sig in kernel_module.step.signatures:
        leaves = [leaf for arg in sig for leaf in _integer_leaves(arg)]
        assert len(leaves) > 20  # the named tuples were opened
        for dtype in leaves:
            assert isinstance(dtype, (numba.types.Integer, numba.types.Boolean)), (sig, dtype)
    wd, n_groups = core._watchdog_arrays, len(FIXED.groups)
    fuse, dev = np.ones(n_groups, dtype=np.bool_), np.zeros(core._gains.C.shape[0], dtype=np.int64)
    state = kernel_module.LawState(*(a.copy() for a in core.state))
    # the allocation's constants as the law passes them (integers built once from the floats)
    alloc = allocation_module.FixedAllocation.from_float(allocation_module.Allocation(
        0.94, (math.radians(-43.3), math.radians(46.7)), math.radians(10.0), math.radians(170.0))).with_limit(1 << 28)
    assert alloc.dtype == np.int64
    gains = core._gains._replace(allocation=alloc)
    wd_scratch = wd._replace(newest_valid=wd.newest_valid.copy(), last_used=wd.last_used.copy(),
                             holdoff=wd.holdoff.copy())
    for kernel in (allocation_module.allocate_bam, allocation_module.equivalent_bam, allocation_module.atan2_bam,
                   allocation_module.sincos_bam, allocation_module.isqrt):
        assert kernel in kernels
    irs = (_fresh_llvm(kernel_module.tick, state, gains, fuse, dev, False)
           + _fresh_llvm(kernel_module.step, TICK_NS, core.samples, wd_scratch, state, gains)
           + _fresh_llvm(allocation_module.allocate_bam, 12345, -67890, alloc)
           + _fresh_llvm(allocation_module.equivalent_bam, 1 << 30, 3 << 30, alloc, -(1 << 31), (1 << 31) - 1)
           + _fresh_llvm(watchdog_module.offer_kernel, wd.newest_valid.copy(), wd.last_used.copy(),
                         wd.holdoff.copy(), wd.timeouts, 0, 5, TICK_NS, True)
           + _fresh_llvm(watchdog_module.status_kernel, wd.newest_valid, wd.timeouts, 0, 7, TICK_NS))
    assert irs and all("define" in ir for ir in irs)  # real IR, so the scan below can fail
    for ir in irs:
        for op in ("fadd", "fsub", "fmul", "fdiv", "sitofp", "uitofp", "fptosi", "fptoui", "fcmp"):
            assert f" {op} " not in ir, op
