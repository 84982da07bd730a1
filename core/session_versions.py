"""What each session version means: the rules and defaults it was written under, frozen.

A session is read with *every* setting pinned: the values it holds, and for the rest the frozen
table of the version (for version 1, of the era) that wrote it, never ``core.options``' current
defaults. So a later change of a default or of the energy cannot change the mesh an old session
gives; changing a default of ``core.options.SETTINGS`` means a new session version (a test
compares the current version's table, ``CURRENT``, with the settings table). Version 2 holds the
defaults of 2026-12-16 (w_rot = 5); version 3 those since issue 20's measured change of the
solver's balance (``docs/QUALITY.md``, "The solver's balance") and its collapse in rounds on
meshes over 50,000 vertices (``collapse_order``: versions 1 and 2 keep the exact greedy order,
so their key points): a version 2 session that leaves a setting out keeps version 2's value
for it.

Version 1 was written by four writers of main, found in its history (``git log -- core/session.py
core/options.py core/solver/energy.py``); tests/fixtures/sessions holds a session and the mesh
each gave, made by those commits:

=====================  ==============  ===============================================  ========
era                    commits         form                                             energy
=====================  ==============  ===============================================  ========
first release          39de650 …       ``nodes``/``k``/``weights`` at the top level,    sums
                                       ``solver`` = w_reg, w_rot, epsilon,
                                       max_iterations; no ``graph``
graph settings         067a1f9 …       as above plus ``graph`` = sampling, blending,    sums
                                       length_weight (``w_con``, soft handles later)
options, plain sums    1730ca7 …       ``graph`` and ``solver`` with every setting      sums
                       7bdabd3
options, scale-free    138e363 …       the same form                                    scale-free
                       9300bb2
=====================  ==============  ===============================================  ========

The first two forms are recognised by their exact key sets (``v1_era``): no other writer made
them. The last two cannot be told apart — the same keys, only their meaning changed — so such a
version 1 session is refused in one line until ``edgedeform session upgrade … --energy`` says
which it is. A session whose graph cannot be built as it was then (``unreproducible``) is
refused with the reason.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

from edgedeform.core.options import SETTINGS, GraphOptions, SolverOptions

SESSION_VERSION = 3
# An old session "gives its old mesh" when no point is further from it than this fraction of
# the bounding-box diagonal: the old solves stopped at ε = 1e-6 on other paths, measured at most
# 1.2e-4 (docs/ROBUSTNESS.md); the other era's energy is 4e-3 to 9e-2 away.
REPRODUCED = 2.5e-4


@dataclass(frozen=True)
class Era:
    """The rules a group of sessions was written under.

    ``settings`` holds a value for every setting (frozen); ``later`` the settings added to
    ``core.options`` after the era, with the value that keeps the era's meaning.
    """

    name: str
    written: str  # "written by …", for messages
    settings: Mapping[str, Any]
    later: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))

    @property
    def energy(self) -> str:
        return self.settings["energy"]


def _frozen(**values: Any) -> Mapping[str, Any]:
    return MappingProxyType(dict(values))


# Settings that version 1 never had, pinned to what every version 1 session was solved with.
# THE ONE SPOT for later settings: ``econ`` (how E_con weighs the soft handles, issue 17)
# gives version 1 sessions their rule, a mean over all handles. ``collapse_order`` (issue 20)
# gives them the exact greedy order every version 1 graph was built with (their key points).
# ``scale_rigidity`` (issue 20) gives every era before it the paper's E_rot, λ = 1.
V1_LATER_SETTINGS = MappingProxyType({"econ": "mean", "collapse_order": "exact",
                                      "scale_rigidity": 1.0})  # fmt: skip

FIRST_RELEASE = Era(
    "first-release",
    "by the first release (2026-12-12, commit 39de650)",
    _frozen(
        nodes=200, k=4, weights="sumner",
        sampling="collapse", blending="euclidean", length_weight=0.0,  # no α then: Eq. 2
        w_reg=10.0, w_rot=1.0, w_con=1000.0,  # no soft handles then: w_con never applied
        energy="sums", epsilon=1e-6, max_iterations=50,
    ),  # fmt: skip
    V1_LATER_SETTINGS,
)
GRAPH_SETTINGS = Era(
    "graph-settings",
    "with graph settings, before the options table (2026-12-12, commits 067a1f9 to ff9b5a6)",
    _frozen(
        nodes=200, k=4, weights="sumner",
        sampling="collapse", blending="euclidean", length_weight=1e-3,
        w_reg=10.0, w_rot=1.0, w_con=1000.0,
        energy="sums", epsilon=1e-6, max_iterations=50,
    ),  # fmt: skip
    V1_LATER_SETTINGS,
)
BEFORE_SCALE_FREE = Era(
    "sums",
    "before the scale-free energy (2026-12-15, commits 1730ca7 to 7bdabd3)",
    _frozen(
        nodes=200, k=4, weights="sumner",
        sampling="collapse", blending="graph", length_weight=1e-3,
        w_reg=10.0, w_rot=1.0, w_con=1000.0,
        energy="sums", epsilon=1e-6, max_iterations=50,
    ),  # fmt: skip
    V1_LATER_SETTINGS,
)
SCALE_FREE = Era(
    "scale-free",
    "with the scale-free energy (2026-12-15, commits 138e363 to 9300bb2)",
    _frozen(
        nodes=200, k=6, weights="sumner",
        sampling="farthest", blending="graph", length_weight=1e-3,
        w_reg=10.0, w_rot=5.0, w_con=30000.0,
        energy="scale-free", epsilon=1e-6, max_iterations=50,
    ),  # fmt: skip
    V1_LATER_SETTINGS,
)
V2 = Era(
    "2",
    "by version 2",
    _frozen(
        nodes=200, k=6, weights="sumner",
        sampling="collapse", blending="graph", length_weight=100.0,
        w_reg=10.0, w_rot=5.0, w_con=30000.0,
        energy="scale-free", econ="per-handle", epsilon=1e-6, max_iterations=50,
        scale_rigidity=1.0,  # added with the setting (issue 20): the paper's E_rot, as then
        collapse_order="exact",  # added with the setting (issue 20): the exact order, as then
    ),  # fmt: skip
)
# Version 3 (issue 20): w_rot 5 → 1, less rigidity against smoothness, measured on the four
# training sets of captured poses at 8 and 32 handles (docs/QUALITY.md), and the collapse in
# threshold rounds on meshes over 50,000 vertices (docs/BENCHMARKS.md); the rest as version 2.
V3 = Era(
    "3",
    "by version 3",
    _frozen(
        nodes=200, k=6, weights="sumner",
        sampling="collapse", blending="graph", length_weight=100.0,
        w_reg=10.0, w_rot=1.0, w_con=30000.0,
        energy="scale-free", econ="per-handle", epsilon=1e-6, max_iterations=50,
        scale_rigidity=1.0,  # added with the setting (issue 20): the paper's E_rot
        collapse_order="rounds",  # issue 20: threshold rounds above 50,000 vertices
    ),  # fmt: skip
)
# The era of each current version number (version 1 has several: ``V1_ERAS``).
BY_VERSION = MappingProxyType({2: V2, 3: V3})
CURRENT = BY_VERSION[SESSION_VERSION]
V1_ERAS = (FIRST_RELEASE, GRAPH_SETTINGS, BEFORE_SCALE_FREE, SCALE_FREE)
# ``session upgrade --energy``: the two eras that one version 1 form was written under.
V1_BY_ENERGY = MappingProxyType({"sums": BEFORE_SCALE_FREE, "scale-free": SCALE_FREE})

#: A version 1 session in none of the writers' forms was written by hand: it is read with the
#: rules of the last version 1 release (whose README showed how to write one).
HAND_WRITTEN_V1 = SCALE_FREE

_FIRST_SOLVER = {"w_reg", "w_rot", "epsilon", "max_iterations"}
_SIDE_KEYS = {"edgedeform_session", "mesh", "mesh_sha256", "scenario", "recovery"}
# What every writer from 1730ca7 to 9300bb2 wrote, before and after 138e363 alike.
_BOTH_ERAS_TOP = {"mesh", "mesh_sha256", "graph", "solver", "fixed", "moved"}
_BOTH_ERAS_GRAPH = {"nodes", "k", "weights", "sampling", "blending", "length_weight"}
_BOTH_ERAS_SOLVER = _FIRST_SOLVER | {"w_con"}


def _keys(value: Any) -> set | None:
    return set(value) if isinstance(value, dict) else None


def v1_era(document: dict) -> Era | None:
    """The era of a version 1 document whose keys only one writer made, else None.

    The first release wrote ``nodes``, ``k``, ``weights``, ``fixed``, ``moved`` and a ``solver``
    of exactly w_reg, w_rot, epsilon, max_iterations, and no ``graph``; from 067a1f9 a ``graph``
    of exactly sampling, blending, length_weight joined them (and ``w_con``, soft handles from
    3855d44). Any other form (every writer since 1730ca7, ``v1_of_both_eras``, and hand-written
    sessions) is None.
    """
    top = set(document) - _SIDE_KEYS
    solver = _keys(document.get("solver"))
    written = {"nodes", "k", "weights", "fixed", "moved", "solver"}
    if top == written and solver == _FIRST_SOLVER:
        return FIRST_RELEASE
    soft = {"soft_fixed", "soft_moved"}
    if (
        written | {"graph"} <= top <= written | {"graph"} | soft
        and _keys(document.get("graph")) == {"sampling", "blending", "length_weight"}
        and solver in (_FIRST_SOLVER, _FIRST_SOLVER | {"w_con"})
    ):
        return GRAPH_SETTINGS
    return None


def v1_of_both_eras(document: dict) -> bool:
    """True for the version 1 form that the writers made both before and after the energy change
    of 138e363 (every graph setting and the five solver settings of then, with the mesh's
    SHA-256): only ``session upgrade --energy`` or ``--reference-mesh`` can tell which it is.
    Any other form ``v1_era`` does not know was written by hand (``HAND_WRITTEN_V1``)."""
    top = set(document) - {"edgedeform_session", "scenario", "recovery"}
    return (
        _BOTH_ERAS_TOP <= top <= _BOTH_ERAS_TOP | {"soft_fixed", "soft_moved"}
        and _keys(document.get("graph")) == _BOTH_ERAS_GRAPH
        and _keys(document.get("solver")) == _BOTH_ERAS_SOLVER
    )


def pinned_options(
    era: Era, graph: Mapping[str, Any], solver: Mapping[str, Any]
) -> tuple[GraphOptions, SolverOptions]:
    """Options with every setting explicit: the checked values given, the era's for the rest.

    Raises RuntimeError when the era's table misses a setting of ``core.options`` (a new
    setting needs its value for every era here, or in ``V1_LATER_SETTINGS``).
    """
    table = {**era.settings, **era.later}
    missing = sorted(set(SETTINGS) - set(table))
    if missing:
        raise RuntimeError(f"session era {era.name!r} pins no value for {missing[0]!r}")

    def values(cls: type, given: Mapping[str, Any]) -> dict[str, Any]:
        return {f.name: given.get(f.name, table[f.name]) for f in fields(cls)}

    graph_options = GraphOptions(**values(GraphOptions, graph))
    return graph_options, SolverOptions(**values(SolverOptions, solver))


def unreproducible(era: Era, graph: GraphOptions) -> str | None:
    """Why a session of ``era`` with these graph settings cannot give its old mesh, or None.

    Before 138e363 farthest-point nodes with graph blending were joined by Sumner's
    nearest-node edges; since 697a9cb by the cells that touch along the surface, and the old
    edges are no longer built with graph blending.
    """
    if era.energy == "sums" and graph.sampling == "farthest" and graph.blending == "graph":
        return (
            "farthest-point nodes with graph blending were joined by Sumner's nearest-node "
            "edges then, a graph this version no longer builds; its old mesh cannot be "
            "reproduced (rebuild it as a new session)"
        )
    return None
