"""DAQP's C solver, driven once for all of qpucm: the update and the solve of a persistent
workspace, from the kernels without a return to Python, and from Python
(:class:`qpucm.solvers.daqp_.DAQPSolver`, the reference step's backend) through the same
functions.

The daqp extension module exports the C functions that ``daqp.Model`` and ``daqp.solve``
wrap: ``allocate_daqp_settings``, ``setup_daqp_main``, ``daqp_update_ldp``, ``daqp_solve``,
``free_daqp_workspace`` and ``free_daqp_ldp``. This module makes the calls ``daqp.Model``
makes, in its order, on the same data (:func:`setup` with :data:`INIT_MODEL`,
:func:`update`, :func:`solve_once`), and the setup ``daqp.solve`` makes
(:data:`INIT_STATELESS`); the solutions, flags and iterations are theirs exactly (==)
(``tests/test_daqp_c.py``, ``tests/test_solvers_daqp.py``).

The kernels reach C through numba intrinsics that call a function address held in an
int64 array (``fn``): an address in the compiled code itself would be a "dynamic global",
which numba does not cache. Under ``NUMBA_DISABLE_JIT=1`` the same calls go through
ctypes.

The struct layouts are DAQP 0.11's on a 64-bit platform (``csrc/include/types.h`` and
``api.h``); :func:`availability` says why the bridge cannot be used (another DAQP series,
another pointer size, or a self-check on small QPs whose solutions are known in closed form
that it fails); the compiled engine then falls back to the reference step, and
:class:`~qpucm.solvers.daqp_.DAQPSolver` refuses to be made.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import functools
import importlib.metadata
from typing import Any

import numpy as np

from qpucm.kernels.jit import JIT_ENABLED, njit

#: The DAQP series whose struct layouts this module knows.
SERIES = "0.11."

# DAQPWorkspace (328 bytes; a larger zeroed buffer stands in for calloc)
WORK_BYTES = 512
W_SENSE, W_SETTINGS = 64, 224
# DAQPProblem (80 bytes): n, m, ms (int32), then H, f, A, bupper, blower, sense,
# break_points (pointers), nh, problem_type (int32)
QP_WORDS = 10
Q_N, Q_M, Q_MS, Q_H, Q_F, Q_A, Q_BU, Q_BL, Q_SENSE, Q_BP, Q_NH, Q_TYPE = (
    0, 4, 8, 16, 24, 32, 40, 48, 56, 64, 72, 76
)  # fmt: skip
# DAQPResult (64 bytes): x, lam (pointers), fval, soft_slack, exitflag, iter, nodes,
# solve_time, setup_time
RES_WORDS = 8
R_X, R_LAM, R_EXIT, R_ITER = 0, 8, 32, 36
#: DAQPSettings: (name, byte offset, is an int)
SETTINGS = (
    ("primal_tol", 0, False), ("dual_tol", 8, False), ("zero_tol", 16, False),
    ("pivot_tol", 24, False), ("progress_tol", 32, False), ("cycle_tol", 40, True),
    ("iter_limit", 44, True), ("fval_bound", 48, False), ("eps_prox", 56, False),
    ("eta_prox", 64, False), ("rho_soft", 72, False), ("rel_subopt", 80, False),
    ("abs_subopt", 88, False), ("sing_tol", 96, False), ("refactor_tol", 104, False),
    ("time_limit", 112, False), ("w_soft", 120, False), ("eq_reduction", 128, True),
    ("presolve", 132, True),
)  # fmt: skip
#: Settings the bridge does not set (daqp.Model refreshes the soft weights for them).
UNSUPPORTED_SETTINGS = ("rho_soft", "w_soft")

# DAQP_UPDATE_* masks
UPDATE_RINV, UPDATE_M, UPDATE_V, UPDATE_D, UPDATE_SENSE = 1, 2, 4, 8, 16
UPDATE_UNCONSTRAINED, UPDATE_ELIMINATE = 64, 128
#: :func:`setup`'s extra mask: ``setup_daqp``'s (``daqp.Model.setup``: a workspace to update
#: later), or ``daqp_quadprog``'s (``daqp.solve``: the unconstrained optimum tried first and
#: the equalities eliminated, for a workspace solved once and freed).
INIT_MODEL, INIT_STATELESS = 0, UPDATE_UNCONSTRAINED | UPDATE_ELIMINATE
#: What changed before a solve: everything, the linear term, or the bounds and the linear
#: term (the masks ``daqp.Model.update`` forms for those arguments).
ALL, F_ONLY, BOUNDS = 0, 1, 2
#: The return value of :func:`solve` when the setup (or an update) failed.
SETUP_FAILED = -1000

# fn: the C functions' addresses
(F_UPDATE, F_SOLVE, F_SETUP, F_ALLOC_SETTINGS, F_FREE_WORK, F_FREE_LDP, F_CLOCK) = range(7)
N_FN = 7
# mem: addresses and state of one workspace
(M_WORK, M_QP, M_RES, M_SENSE, M_TIMESPEC, M_SETUP_T, M_HAS_MODEL, M_ITER) = range(8)
N_MEM = 8
# acc, the caller's accumulators: the solve seconds, a time stamp the caller may keep, the
# solves and their iterations (floats, summed by :func:`solve`)
ACC_SECONDS, ACC_STAMP, ACC_SOLVES, ACC_ITERS = range(4)
ACC_SIZE = 4
_CLOCK_MONOTONIC = 1


# -- the calls (numba intrinsics; ctypes under NUMBA_DISABLE_JIT) ------------------------

# the calls: numba intrinsics, or ctypes under NUMBA_DISABLE_JIT (same names, same use)
call_i_ipp: Any
call_i_ip: Any
call_i_pppi: Any
call_v_pp: Any
call_v_p: Any
load_i32: Any
load_i64: Any
load_f64: Any
store_i32: Any
store_i64: Any
store_f64: Any

if JIT_ENABLED:
    from llvmlite import ir
    from numba import types
    from numba.extending import intrinsic as _numba_intrinsic

    intrinsic: Any = _numba_intrinsic

    _I8P = ir.IntType(8).as_pointer()
    _I32 = ir.IntType(32)

    def _ptr(builder: Any, v: Any) -> Any:
        return builder.inttoptr(v, _I8P)

    @intrinsic
    def _jit_call_i_ipp(typingctx: Any, fn: Any, i: Any, a: Any, b: Any) -> Any:
        """``int f(int, void*, void*)`` at address ``fn``."""
        sig = types.int32(types.int64, types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fnty = ir.FunctionType(_I32, [_I32, _I8P, _I8P])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(
                f, [builder.trunc(args[1], _I32), _ptr(builder, args[2]), _ptr(builder, args[3])]
            )

        return sig, codegen

    @intrinsic
    def _jit_call_i_ip(typingctx: Any, fn: Any, i: Any, a: Any) -> Any:
        """``int f(int, void*)`` at address ``fn``."""
        sig = types.int32(types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fnty = ir.FunctionType(_I32, [_I32, _I8P])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            return builder.call(f, [builder.trunc(args[1], _I32), _ptr(builder, args[2])])

        return sig, codegen

    @intrinsic
    def _jit_call_i_pppi(typingctx: Any, fn: Any, a: Any, b: Any, c: Any, i: Any) -> Any:
        """``int f(void*, void*, void*, int)`` at address ``fn``."""
        sig = types.int32(types.int64, types.int64, types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fnty = ir.FunctionType(_I32, [_I8P, _I8P, _I8P, _I32])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            ptrs = [_ptr(builder, v) for v in args[1:4]]
            return builder.call(f, ptrs + [builder.trunc(args[4], _I32)])

        return sig, codegen

    @intrinsic
    def _jit_call_v_pp(typingctx: Any, fn: Any, a: Any, b: Any) -> Any:
        """``void f(void*, void*)`` at address ``fn``."""
        sig = types.void(types.int64, types.int64, types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fnty = ir.FunctionType(ir.VoidType(), [_I8P, _I8P])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [_ptr(builder, args[1]), _ptr(builder, args[2])])
            return context.get_dummy_value()

        return sig, codegen

    @intrinsic
    def _jit_call_v_p(typingctx: Any, fn: Any, a: Any) -> Any:
        """``void f(void*)`` at address ``fn``."""
        sig = types.void(types.int64, types.int64)

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fnty = ir.FunctionType(ir.VoidType(), [_I8P])
            f = builder.inttoptr(args[0], fnty.as_pointer())
            builder.call(f, [_ptr(builder, args[1])])
            return context.get_dummy_value()

        return sig, codegen

    def _load(kind: Any, width: Any) -> Any:
        @intrinsic
        def load(typingctx: Any, addr: Any) -> Any:
            sig = kind(types.int64)

            def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
                return builder.load(builder.inttoptr(args[0], width.as_pointer()))

            return sig, codegen

        return load

    def _store(kind: Any, width: Any) -> Any:
        @intrinsic
        def store(typingctx: Any, addr: Any, value: Any) -> Any:
            sig = types.void(types.int64, kind)

            def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
                builder.store(args[1], builder.inttoptr(args[0], width.as_pointer()))
                return context.get_dummy_value()

            return sig, codegen

        return store

    call_i_ipp, call_i_ip, call_i_pppi = _jit_call_i_ipp, _jit_call_i_ip, _jit_call_i_pppi
    call_v_pp, call_v_p = _jit_call_v_pp, _jit_call_v_p
    load_i32 = _load(types.int32, _I32)
    load_i64 = _load(types.int64, ir.IntType(64))
    load_f64 = _load(types.float64, ir.DoubleType())
    store_i32 = _store(types.int32, _I32)
    store_i64 = _store(types.int64, ir.IntType(64))
    store_f64 = _store(types.float64, ir.DoubleType())

else:  # plain Python: the same calls through ctypes

    def _cfunc(restype: Any, *argtypes: Any) -> Any:
        proto = ctypes.CFUNCTYPE(restype, *argtypes)
        return lambda fn, *args: proto(int(fn))(*(int(a) for a in args))

    _VP, _CI = ctypes.c_void_p, ctypes.c_int
    _ipp = _cfunc(_CI, _CI, _VP, _VP)
    _ip = _cfunc(_CI, _CI, _VP)
    _pppi = _cfunc(_CI, _VP, _VP, _VP, _CI)
    _vpp = _cfunc(None, _VP, _VP)
    _vp = _cfunc(None, _VP)

    def _py_call_i_ipp(fn: int, i: int, a: int, b: int) -> int:
        return int(_ipp(fn, i, a, b))

    def _py_call_i_ip(fn: int, i: int, a: int) -> int:
        return int(_ip(fn, i, a))

    def _py_call_i_pppi(fn: int, a: int, b: int, c: int, i: int) -> int:
        return int(_pppi(fn, a, b, c, i))

    def _py_call_v_pp(fn: int, a: int, b: int) -> None:
        _vpp(fn, a, b)

    def _py_call_v_p(fn: int, a: int) -> None:
        _vp(fn, a)

    def _load_c(ctype: Any) -> Any:
        return lambda addr: ctype.from_address(int(addr)).value

    def _store_c(ctype: Any) -> Any:
        def store(addr: int, value: Any) -> None:
            ctype.from_address(int(addr)).value = value

        return store

    load_i32, load_i64 = _load_c(ctypes.c_int32), _load_c(ctypes.c_int64)
    load_f64 = _load_c(ctypes.c_double)
    store_i32, store_i64 = _store_c(ctypes.c_int32), _store_c(ctypes.c_int64)
    store_f64 = _store_c(ctypes.c_double)

    call_i_ipp, call_i_ip, call_i_pppi = _py_call_i_ipp, _py_call_i_ip, _py_call_i_pppi
    call_v_pp, call_v_p = _py_call_v_pp, _py_call_v_p


# -- the kernels -------------------------------------------------------------------------


@njit
def now_s(fn: np.ndarray, mem: np.ndarray) -> float:
    """CLOCK_MONOTONIC in seconds (the clock of ``time.perf_counter`` on Linux)."""
    ts = mem[M_TIMESPEC]
    call_i_ip(fn[F_CLOCK], _CLOCK_MONOTONIC, ts)
    return load_i64(ts) + load_i64(ts + 8) * 1e-9


@njit
def drop(fn: np.ndarray, mem: np.ndarray) -> None:
    """Free the workspace's C memory and zero it (a later solve sets it up again)."""
    work = mem[M_WORK]
    if mem[M_HAS_MODEL] != 0 or load_i64(work + W_SETTINGS) != 0:
        call_v_p(fn[F_FREE_WORK], work)
        call_v_p(fn[F_FREE_LDP], work)
    for i in range(WORK_BYTES // 8):
        store_i64(work + 8 * i, 0)
    mem[M_HAS_MODEL] = 0


@njit
def setup(fn: np.ndarray, mem: np.ndarray, settings: np.ndarray, init: int) -> int:
    """A fresh workspace with ``settings`` (NaN: DAQP's default), as ``daqp.Model()`` and
    its ``settings`` and ``setup`` (``init`` :data:`INIT_MODEL`), or as ``daqp.solve``
    (:data:`INIT_STATELESS`); DAQP's setup flag (< 0: failed, the workspace dropped)."""
    drop(fn, mem)
    work, qp = mem[M_WORK], mem[M_QP]
    call_v_p(fn[F_ALLOC_SETTINGS], work)
    _write_settings(load_i64(work + W_SETTINGS), settings)
    store_i64(qp + Q_SENSE, mem[M_SENSE])  # the caller's sense, not a freed workspace's
    flag = call_i_pppi(fn[F_SETUP], qp, work, mem[M_SETUP_T], init)
    if flag < 0:
        drop(fn, mem)
        return flag
    mem[M_HAS_MODEL] = 1
    return flag


@njit
def _write_settings(at: int, settings: np.ndarray) -> None:
    for i in range(settings.shape[0]):
        v = settings[i]
        if v != v:  # NaN: keep DAQP's default
            continue
        if _IS_INT[i]:
            store_i32(at + _OFFSETS[i], np.int32(v))
        else:
            store_f64(at + _OFFSETS[i], v)


_OFFSETS = np.array([o for _, o, _ in SETTINGS], dtype=np.int64)
_IS_INT = np.array([is_int for _, _, is_int in SETTINGS], dtype=np.bool_)


@njit
def solve_once(fn: np.ndarray, mem: np.ndarray) -> int:
    """``daqp_solve`` on the workspace as it is (``daqp.Model.solve``): DAQP's exit flag
    (1: optimal), the iterations in ``mem[M_ITER]``, x in the caller's array."""
    res = mem[M_RES]
    store_i64(res + 16, 0)  # fval, soft_slack, exitflag/iter, nodes, times: as daqp.Model
    store_i64(res + 24, 0)
    store_i64(res + 32, 0)
    store_i64(res + 40, 0)
    call_v_pp(fn[F_SOLVE], res, mem[M_WORK])
    mem[M_ITER] = load_i32(res + R_ITER)
    return load_i32(res + R_EXIT)


@njit
def update(fn: np.ndarray, mem: np.ndarray, changed: int) -> int:
    """Refresh a set-up workspace from the caller's arrays after ``changed`` data
    (:data:`ALL`, :data:`F_ONLY`, :data:`BOUNDS`), as ``daqp.Model.update`` with those
    arguments; DAQP's flag (< 0: failed)."""
    if changed == F_ONLY:
        mask = UPDATE_V
    elif changed == BOUNDS:
        mask = UPDATE_V | UPDATE_D
    else:  # H and A too: DAQP keeps its own working set (sense) from the last solve
        store_i64(mem[M_QP] + Q_SENSE, load_i64(mem[M_WORK] + W_SENSE))
        mask = UPDATE_RINV | UPDATE_M | UPDATE_V | UPDATE_D | UPDATE_SENSE
    return call_i_ipp(fn[F_UPDATE], mask, mem[M_WORK], mem[M_QP])


@njit
def solve(
    fn: np.ndarray, mem: np.ndarray, settings: np.ndarray, acc: np.ndarray, changed: int
) -> int:
    """Solve after ``changed`` data (:data:`ALL`, :data:`F_ONLY`, :data:`BOUNDS`), as
    :class:`qpucm.solvers.daqp_.DAQPSolver` does with the same functions (its retry made by
    :class:`~qpucm.solvers.problem.QPSolver`): an update and a solve of the workspace; a
    failure that reused it is retried once from a fresh one; a failure drops it. Returns
    DAQP's exit flag (1: optimal) or :data:`SETUP_FAILED`; the iterations in ``mem[M_ITER]``.
    Adds the seconds to ``acc[ACC_SECONDS]``, 1 to ``acc[ACC_SOLVES]`` and the iterations to
    ``acc[ACC_ITERS]`` (a retry's included, as :class:`qpucm.solvers.problem.QPSolver`
    counts them).
    """
    t = now_s(fn, mem)
    flag = _update_or_setup_and_solve(fn, mem, settings, changed)
    acc[ACC_SECONDS] += now_s(fn, mem) - t
    acc[ACC_SOLVES] += 1.0
    acc[ACC_ITERS] += mem[M_ITER]
    return flag


@njit
def _update_or_setup_and_solve(
    fn: np.ndarray, mem: np.ndarray, settings: np.ndarray, changed: int
) -> int:
    """:func:`solve`'s update and solve, or its fresh setup and solve (see there)."""
    first = 0
    if mem[M_HAS_MODEL] != 0:
        flag = update(fn, mem, changed)
        if flag >= 0:
            flag = solve_once(fn, mem)
            if flag > 0:
                return flag
            first = mem[M_ITER]
        drop(fn, mem)
    flag = setup(fn, mem, settings, INIT_MODEL)
    if flag < 0:
        mem[M_ITER] = first
        return SETUP_FAILED
    flag = solve_once(fn, mem)
    mem[M_ITER] += first
    if flag <= 0:
        drop(fn, mem)
    return flag


# -- Python side -------------------------------------------------------------------------

_WHY: str | None = None


def functions() -> np.ndarray:
    """The C functions' addresses, in the order of the ``F_*`` indices (int64)."""
    return np.array(_addresses(), dtype=np.int64)


@functools.cache
def _addresses() -> tuple[int, ...]:
    import daqp

    lib = ctypes.CDLL(daqp.__file__)
    libc = ctypes.CDLL(ctypes.util.find_library("c") or None)
    names = ("daqp_update_ldp", "daqp_solve", "setup_daqp_main", "allocate_daqp_settings",
             "free_daqp_workspace", "free_daqp_ldp")  # fmt: skip
    out = [ctypes.cast(getattr(lib, n), ctypes.c_void_p).value for n in names]
    out.append(ctypes.cast(libc.clock_gettime, ctypes.c_void_p).value)
    if any(a is None for a in out):
        raise OSError("a C function of daqp or libc has no address")
    return tuple(int(a) for a in out if a is not None)


def availability() -> str:
    """Why the bridge cannot be used here ("" when it can): checked once per process."""
    global _WHY
    if _WHY is None:
        _WHY = _check()
    return _WHY


def _check() -> str:
    try:
        version = importlib.metadata.version("daqp")
    except importlib.metadata.PackageNotFoundError:
        return "daqp is not installed"
    if not version.startswith(SERIES):
        return f"daqp {version}: its C structs are known for daqp {SERIES}x only"
    if ctypes.sizeof(ctypes.c_void_p) != 8:
        return "a 32-bit platform"
    try:
        return _solves_known_qps()
    except (OSError, AttributeError) as err:  # the library or a symbol is missing
        return f"daqp's C functions are not reachable: {err}"


def settings_vector(options: dict[str, Any]) -> np.ndarray:
    """DAQP settings as the kernels' vector (NaN: DAQP's default). Raises KeyError naming
    a setting it cannot set."""
    names = [n for n, _, _ in SETTINGS]
    out = np.full(len(names), np.nan)
    for key, value in options.items():
        if key not in names or key in UNSUPPORTED_SETTINGS:
            raise KeyError(key)
        out[names.index(key)] = float(value)
    return out


class Workspace:
    """The C-side state of one DAQP problem ``lower <= [I; A] x <= upper`` (box rows first),
    on arrays the caller fills: H (nv, nv), f (nv,), A (n_rows, nv), upper, lower (m,),
    sense (m,) int32, x (nv,) the solution. ``fn``, ``mem``, ``settings`` and ``acc`` are
    what the kernels take (:func:`solve`); the methods call the kernels' functions from
    Python. An empty array is passed to DAQP as NULL, as ``daqp.Model`` passes it."""

    def __init__(
        self,
        H: np.ndarray,
        f: np.ndarray,
        A: np.ndarray,
        upper: np.ndarray,
        lower: np.ndarray,
        sense: np.ndarray,
        x: np.ndarray,
        n_box: int,
        options: dict[str, Any],
    ) -> None:
        self.keep = (H, f, A, upper, lower, sense, x)  # the C structs point into these
        self.work = np.zeros(WORK_BYTES // 8, dtype=np.int64)
        self.qp = np.zeros(QP_WORDS, dtype=np.int64)
        self.res = np.zeros(RES_WORDS, dtype=np.int64)
        self.lam = np.zeros(upper.shape[0])
        self.timespec = np.zeros(2, dtype=np.int64)
        self.setup_t = np.zeros(1)
        q32 = self.qp.view(np.int32)
        q32[Q_N // 4], q32[Q_M // 4], q32[Q_MS // 4] = x.shape[0], upper.shape[0], n_box
        for at, arr in ((Q_H, H), (Q_F, f), (Q_A, A), (Q_BU, upper), (Q_BL, lower)):
            self.qp[at // 8] = _address(arr)
        self.qp[Q_SENSE // 8] = _address(sense)
        self.res[R_X // 8], self.res[R_LAM // 8] = _address(x), _address(self.lam)
        self.fn = functions()
        self.mem = np.zeros(N_MEM, dtype=np.int64)
        self.mem[M_WORK], self.mem[M_QP] = self.work.ctypes.data, self.qp.ctypes.data
        self.mem[M_RES], self.mem[M_SENSE] = self.res.ctypes.data, _address(sense)
        self.mem[M_TIMESPEC] = self.timespec.ctypes.data
        self.mem[M_SETUP_T] = self.setup_t.ctypes.data
        self.settings = settings_vector(options)
        self.acc = np.zeros(ACC_SIZE)  # see ACC_SECONDS

    def solve(self, changed: int) -> int:
        """:func:`solve` on this workspace."""
        return int(solve(self.fn, self.mem, self.settings, self.acc, changed))

    def setup(self, init: int = INIT_MODEL) -> int:
        """:func:`setup` on this workspace."""
        return int(setup(self.fn, self.mem, self.settings, init))

    def update(self, changed: int) -> int:
        """:func:`update` of this (set-up) workspace."""
        return int(update(self.fn, self.mem, changed))

    def solve_once(self) -> int:
        """:func:`solve_once` on this (set-up) workspace; the iterations in
        :attr:`iterations`."""
        return int(solve_once(self.fn, self.mem))

    @property
    def iterations(self) -> int:
        """The iterations of the last solve (:func:`solve`'s: both attempts')."""
        return int(self.mem[M_ITER])

    @property
    def set_up(self) -> bool:
        """Whether the workspace holds a set-up problem (an update can reuse it)."""
        return bool(self.mem[M_HAS_MODEL])

    def drop(self) -> None:
        """:func:`drop`: free the C memory (a later solve sets it up again)."""
        drop(self.fn, self.mem)

    def __reduce__(self) -> Any:
        # a copy would hold the addresses of this one's C memory and arrays (and free them)
        raise TypeError("a DAQP workspace holds C memory: it cannot be copied or pickled")

    def __del__(self) -> None:
        try:
            if self.mem[M_HAS_MODEL] or self.work[W_SETTINGS // 8]:
                drop(self.fn, self.mem)
        except Exception:  # noqa: BLE001 - interpreter shutdown: the process frees it
            pass


def _address(arr: np.ndarray) -> int:
    """The address of ``arr``'s data, 0 (NULL) when it is empty."""
    return int(arr.ctypes.data) if arr.size else 0


def _solves_known_qps() -> str:
    """Solve small QPs whose solutions are known in closed form through every call the
    callers make (both setups, the updates of f, of the bounds and of everything, a setting,
    an infeasible problem): "" when every flag is the known one and every x within 1e-12 of
    the known one, else the first step that went wrong (a wrong struct offset gives garbage).
    """
    h, f0 = np.array([2.0, 4.0, 8.0]), np.array([-1.0, 2.0, -4.0])
    H, f, A = np.diag(h), np.array([-4.0, 8.0, -4.0]), np.ones((1, 3))  # A: x0 + x1 + x2
    upper, lower = np.array([1.0, 1.0, 1.0, 10.0]), np.array([-1.0, -1.0, -1.0, -np.inf])
    sense, x = np.zeros(4, dtype=np.intc), np.zeros(3)
    ws = Workspace(H, f, A, upper, lower, sense, x, 3, {"primal_tol": 1e-9})

    def on_row(h: np.ndarray) -> np.ndarray:  # min sum(h x^2 / 2 + f0 x) with sum(x) = 0
        return np.asarray(-(f0 - np.sum(f0 / h) / np.sum(1.0 / h)) / h)

    def bad(what: str, w: Workspace, flag: int, flag_known: int, known: Any) -> str:
        flag = w.solve_once() if flag >= 0 else SETUP_FAILED
        if flag == flag_known and (flag != 1 or np.max(np.abs(x - known)) <= 1e-12):
            return ""
        return f"daqp's C bridge solves a known QP wrongly ({what}: flag {flag})"

    # each step runs only after the ones before it held (a broken workspace is not updated)
    why = bad("a setup", ws, ws.setup(), 1, [1.0, -1.0, 0.5])  # the box clips -f / h
    f[:] = f0  # -f / h is inside the box
    why = why or bad("an update of f", ws, ws.update(F_ONLY), 1, -f0 / h)
    upper[3] = 0.0  # sum(x) <= 0 now holds
    why = why or bad("an update of the bounds", ws, ws.update(BOUNDS), 1, on_row(h))
    h2 = np.array([4.0, 8.0, 8.0])
    H[:], A[:] = np.diag(h2), 2.0
    why = why or bad("an update of all", ws, ws.update(ALL), 1, on_row(h2))
    ws.drop()
    H[:], A[:], sense[3] = np.diag(h), 1.0, 5  # sum(x) = lower = upper: an equality
    cases: tuple[tuple[str, int, dict[str, Any], float, int], ...] = (
        ("daqp.solve's setup", INIT_STATELESS, {}, 0.0, 1),
        ("iter_limit 1", INIT_MODEL, {"iter_limit": 1}, 0.0, -4),
        ("an infeasible QP", INIT_MODEL, {}, -10.0, -1),
    )
    for what, init, options, bound, flag_known in cases:
        upper[3] = lower[3] = bound
        one = Workspace(H, f, A, upper, lower, sense, x, 3, {"primal_tol": 1e-9, **options})
        why = why or bad(what, one, one.setup(init), flag_known, on_row(h))
        one.drop()
    return why
