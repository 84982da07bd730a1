"""CHOLMOD called directly (ctypes), on the library cvxopt already loads: no new dependency.

cvxopt's interface costs, per new pattern, a triplet build of its sparse matrix (1.7–2.3 ms for
the 39,000 entries of the horse's 32-soft-handle system, issue 20) and offers no given ordering
without also trying AMD; and every call holds the interpreter lock. Here the factor is
analysed and factorised from the pattern's own compressed columns (``indptr``, ``indices``,
values written in place), with the same calls cvxopt makes (``cholmod_l_analyze_p``,
``cholmod_l_factorize``, ``cholmod_l_solve`` column by column) and the same options
(supernodal, postordered, nothing printed): without an ordering the same bytes as cvxopt's
path. With one (``perm``), CHOLMOD uses it alone (``nmethods = 1``), so the analysis skips AMD.

The library is found through cvxopt's own extension module (its symbol table includes the
CHOLMOD it was linked with). The ``cholmod_common`` fields set here (``supernodal``, ``print``,
``nmethods``) are located by the layout of CHOLMOD 3–5 and checked against the defaults
``cholmod_l_start`` writes; on any mismatch, or without cvxopt, ``available()`` is False and
``core.solver.pattern`` keeps cvxopt's interface (or qdldl).

Each ``DirectFactor`` has its own ``cholmod_common`` (CHOLMOD's workspace lives there), and
the calls hold the interpreter lock as cvxopt's do (``ctypes.PyDLL``): a batch's threads then
never run CHOLMOD, or the OpenBLAS bundled with it, at the same time, as before.
"""

from __future__ import annotations

import ctypes
import glob
import os

import numpy as np

_LONG, _REAL, _DOUBLE = 2, 1, 0  # CHOLMOD_LONG, CHOLMOD_REAL, CHOLMOD_DOUBLE
_SYSTEM_A = 0  # CHOLMOD_A: solve A x = b
_GIVEN, _AMD = 1, 2  # CHOLMOD_GIVEN, CHOLMOD_AMD
_SUPERNODAL = 2
_MAX_METHODS = 9  # CHOLMOD_MAXMETHODS
_COMMON_BYTES = 1 << 16  # more than any CHOLMOD's cholmod_common (about 3 KB in 3.0)


class _Sparse(ctypes.Structure):
    _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t),
                ("nzmax", ctypes.c_size_t), ("p", ctypes.c_void_p), ("i", ctypes.c_void_p),
                ("nz", ctypes.c_void_p), ("x", ctypes.c_void_p), ("z", ctypes.c_void_p),
                ("stype", ctypes.c_int), ("itype", ctypes.c_int), ("xtype", ctypes.c_int),
                ("dtype", ctypes.c_int), ("sorted", ctypes.c_int),
                ("packed", ctypes.c_int)]  # fmt: skip


class _Dense(ctypes.Structure):
    _fields_ = [("nrow", ctypes.c_size_t), ("ncol", ctypes.c_size_t),
                ("nzmax", ctypes.c_size_t), ("d", ctypes.c_size_t), ("x", ctypes.c_void_p),
                ("z", ctypes.c_void_p), ("xtype", ctypes.c_int),
                ("dtype", ctypes.c_int)]  # fmt: skip


class _FactorHead(ctypes.Structure):  # the first fields of cholmod_factor
    _fields_ = [("n", ctypes.c_size_t), ("minor", ctypes.c_size_t)]


class _Method(ctypes.Structure):
    _fields_ = [("lnz", ctypes.c_double), ("fl", ctypes.c_double),
                ("prune_dense", ctypes.c_double), ("prune_dense2", ctypes.c_double),
                ("nd_oksep", ctypes.c_double), ("other_1", ctypes.c_double * 4),
                ("nd_small", ctypes.c_size_t), ("other_2", ctypes.c_size_t * 4),
                ("aggressive", ctypes.c_int), ("order_for_lu", ctypes.c_int),
                ("nd_compress", ctypes.c_int), ("nd_camd", ctypes.c_int),
                ("nd_components", ctypes.c_int), ("ordering", ctypes.c_int),
                ("other_3", ctypes.c_size_t * 4)]  # fmt: skip


class _CommonHead(ctypes.Structure):  # cholmod_common up to ``postorder``
    _fields_ = [("dbound", ctypes.c_double), ("grow0", ctypes.c_double),
                ("grow1", ctypes.c_double), ("grow2", ctypes.c_size_t),
                ("maxrank", ctypes.c_size_t), ("supernodal_switch", ctypes.c_double),
                ("supernodal", ctypes.c_int), ("final_asis", ctypes.c_int),
                ("final_super", ctypes.c_int), ("final_ll", ctypes.c_int),
                ("final_pack", ctypes.c_int), ("final_monotonic", ctypes.c_int),
                ("final_resymbol", ctypes.c_int), ("zrelax", ctypes.c_double * 3),
                ("nrelax", ctypes.c_size_t * 3), ("prefer_zomplex", ctypes.c_int),
                ("prefer_upper", ctypes.c_int), ("quick_return_if_not_posdef", ctypes.c_int),
                ("prefer_binary", ctypes.c_int), ("print", ctypes.c_int),
                ("precise", ctypes.c_int), ("try_catch", ctypes.c_int),
                ("error_handler", ctypes.c_void_p), ("nmethods", ctypes.c_int),
                ("current", ctypes.c_int), ("selected", ctypes.c_int),
                ("method", _Method * (_MAX_METHODS + 1)),
                ("postorder", ctypes.c_int)]  # fmt: skip


def _load() -> ctypes.PyDLL | None:
    """CHOLMOD as cvxopt links it: through its extension module, else its bundled copy."""
    try:
        from cvxopt import cholmod
    except ImportError:
        return None
    candidates = [cholmod.__file__]
    root = os.path.dirname(os.path.dirname(cholmod.__file__))
    for folder in ("cvxopt.libs", os.path.join("cvxopt", ".dylibs")):
        candidates += sorted(glob.glob(os.path.join(root, folder, "libcholmod*")))
    for path in candidates:
        try:
            library = ctypes.PyDLL(path)  # the calls keep the interpreter lock
            library.cholmod_l_start  # noqa: B018 - the symbol must be reachable from here
        except (OSError, AttributeError):
            continue
        return library
    return None


def _declare(library: ctypes.PyDLL) -> None:
    pointer = ctypes.c_void_p
    for name, result, arguments in (
        ("cholmod_l_start", ctypes.c_int, [pointer]),
        ("cholmod_l_finish", ctypes.c_int, [pointer]),
        ("cholmod_l_analyze_p", pointer, [ctypes.POINTER(_Sparse), pointer, pointer,
                                          ctypes.c_size_t, pointer]),
        ("cholmod_l_factorize", ctypes.c_int, [ctypes.POINTER(_Sparse), pointer, pointer]),
        ("cholmod_l_solve", ctypes.POINTER(_Dense), [ctypes.c_int, pointer,
                                                     ctypes.POINTER(_Dense), pointer]),
        ("cholmod_l_free_dense", ctypes.c_int, [ctypes.POINTER(ctypes.POINTER(_Dense)),
                                                pointer]),
        ("cholmod_l_free_factor", ctypes.c_int, [ctypes.POINTER(pointer), pointer]),
        ("cholmod_l_amd", ctypes.c_int, [ctypes.POINTER(_Sparse), pointer, ctypes.c_size_t,
                                         pointer, pointer]),
    ):  # fmt: skip
        function = getattr(library, name)
        function.restype, function.argtypes = result, arguments


class _Common:
    """One ``cholmod_common``, started, with cvxopt's options (supernodal, nothing printed)."""

    def __init__(self, library: ctypes.PyDLL) -> None:
        self._library = library
        self.buffer = ctypes.create_string_buffer(_COMMON_BYTES)
        self.address = ctypes.addressof(self.buffer)
        if not library.cholmod_l_start(self.address):
            raise OSError("cholmod_l_start failed")
        self.head = _CommonHead.from_buffer(self.buffer)
        self.head.print = 0
        self.head.supernodal = _SUPERNODAL

    def __del__(self) -> None:
        self._library.cholmod_l_finish(self.address)


def _layout_holds(library: ctypes.PyDLL) -> bool:
    """Whether the fields this module writes are where ``_CommonHead`` says: the defaults
    ``cholmod_l_start`` sets (CHOLMOD's ``cholmod_l_defaults``) read back there."""
    buffer = ctypes.create_string_buffer(_COMMON_BYTES)
    if not library.cholmod_l_start(ctypes.addressof(buffer)):
        return False
    head = _CommonHead.from_buffer(buffer)
    expected = (
        head.dbound == 0.0 and head.grow0 == 1.2 and head.grow1 == 1.2 and head.grow2 == 5
        and head.maxrank == 8 and head.supernodal_switch == 40.0 and head.supernodal == 1
        and head.final_asis == 1 and list(head.zrelax) == [0.8, 0.1, 0.05]
        and list(head.nrelax) == [4, 16, 48] and head.print == 3 and head.nmethods == 0
        and head.method[0].ordering == _GIVEN and head.method[1].ordering == _AMD
        and head.method[0].prune_dense == 10.0 and head.postorder == 1
    )  # fmt: skip
    library.cholmod_l_finish(ctypes.addressof(buffer))
    return bool(expected)


_LIBRARY = _load()
if _LIBRARY is not None:
    try:
        _declare(_LIBRARY)
        if not _layout_holds(_LIBRARY):
            _LIBRARY = None
    except (OSError, AttributeError):  # pragma: no cover - a CHOLMOD without these symbols
        _LIBRARY = None


def available() -> bool:
    """Whether ``DirectFactor`` can be used here."""
    return _LIBRARY is not None


def _upper_pattern(indptr: np.ndarray, indices: np.ndarray) -> _Sparse:
    """A cholmod_sparse header (upper triangle, sorted, packed) over these int64 arrays."""
    matrix = _Sparse()
    matrix.nrow = matrix.ncol = len(indptr) - 1
    matrix.nzmax = len(indices)
    matrix.p, matrix.i = indptr.ctypes.data, indices.ctypes.data
    matrix.stype, matrix.itype, matrix.xtype, matrix.dtype = 1, _LONG, _REAL, _DOUBLE
    matrix.sorted = matrix.packed = 1
    return matrix


def amd_order(indptr: np.ndarray, indices: np.ndarray) -> np.ndarray | None:
    """AMD's fill-reducing ordering (``cholmod_l_amd``) of the symmetric matrix whose upper
    triangle has this CSC pattern (rows ascending per column): perm (n,), row perm[k] of A
    is row k of PAPᵀ; None when it fails. Only when ``available()``."""
    indptr = np.ascontiguousarray(indptr, dtype=np.int64)
    indices = np.ascontiguousarray(indices, dtype=np.int64)
    matrix = _upper_pattern(indptr, indices)
    matrix.xtype = 0  # CHOLMOD_PATTERN: no values
    perm = np.empty(len(indptr) - 1, dtype=np.int64)
    common = _Common(_LIBRARY)
    done = _LIBRARY.cholmod_l_amd(ctypes.byref(matrix), None, 0, perm.ctypes.data,
                                  common.address)  # fmt: skip
    return perm if done else None


class DirectFactor:
    """CHOLMOD's supernodal LLᵀ of the symmetric positive definite matrices whose upper
    triangle has the CSC pattern (``indptr``, ``indices``: rows ascending per column, n
    columns): analysed once (the ordering ``perm``, a permutation of 0..n−1, or CHOLMOD's AMD
    when None), then ``factorize`` with any values, ``solve`` with the last factor.

    Only when ``available()``.
    """

    def __init__(self, indptr: np.ndarray, indices: np.ndarray,
                 perm: np.ndarray | None = None) -> None:  # fmt: skip
        library = _LIBRARY
        self._library = library
        self._common = _Common(library)
        n = len(indptr) - 1
        self.n = n
        self._indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self._indices = np.ascontiguousarray(indices, dtype=np.int64)
        self._values = np.zeros(len(self._indices))
        matrix = _upper_pattern(self._indptr, self._indices)
        matrix.x = self._values.ctypes.data
        self._matrix = matrix
        self._factor = ctypes.c_void_p()
        common = self._common
        if perm is not None:
            self._perm = np.ascontiguousarray(perm, dtype=np.int64)
            common.head.nmethods = 1  # method[0] is CHOLMOD_GIVEN: the ordering alone
            given = self._perm.ctypes.data
        else:
            given = None
        self._factor.value = library.cholmod_l_analyze_p(
            ctypes.byref(matrix), given, None, 0, common.address
        )
        common.head.nmethods = 0
        self.analysed = bool(self._factor.value)

    def factorize(self, values: np.ndarray) -> bool:
        """The numeric factorisation of the matrix with these values (nnz,); False when it
        is not positive definite (or CHOLMOD fails)."""
        if not self.analysed:
            return False
        self._values[:] = values
        done = self._library.cholmod_l_factorize(
            ctypes.byref(self._matrix), self._factor, self._common.address
        )
        head = _FactorHead.from_address(self._factor.value)
        return bool(done) and head.minor >= self.n

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """X with A X = ``rhs`` ((n,) or (n, k)), one column at a time (as cvxopt solves)."""
        rhs = np.asarray(rhs, dtype=np.float64)
        columns = np.array(rhs.reshape(self.n, -1).T, order="C")  # (k, n), a column a row
        out = np.empty_like(columns)
        dense = _Dense()
        dense.nrow, dense.ncol, dense.nzmax, dense.d = self.n, 1, self.n, self.n
        dense.xtype, dense.dtype = _REAL, _DOUBLE
        library, common = self._library, self._common.address
        for c in range(len(columns)):
            dense.x = columns[c].ctypes.data
            solution = library.cholmod_l_solve(_SYSTEM_A, self._factor, ctypes.byref(dense),
                                               common)  # fmt: skip
            if not solution:
                raise MemoryError("cholmod_l_solve failed")
            ctypes.memmove(out[c].ctypes.data, solution.contents.x, 8 * self.n)
            library.cholmod_l_free_dense(ctypes.byref(solution), common)
        return out.T.reshape(rhs.shape)

    def __del__(self) -> None:
        if getattr(self, "_factor", None) is not None and self._factor.value:
            self._library.cholmod_l_free_factor(ctypes.byref(self._factor),
                                                self._common.address)  # fmt: skip
