"""Every setting of edgedeform, defined once: name, default, range and meaning.

Two frozen dataclasses hold them and check every value when they are made, so a bad value is
refused with the setting's name before any work, in the library, the CLI, sessions and the GUI:

- ``GraphOptions``: what the deformation graph is built with (key points, blending);
- ``SolverOptions``: the energy weights and the Gauss–Newton stopping rule.

The table ``SETTINGS`` is what the CLI flags, the session schema and the GUI's controls are made
from; changing a default here changes it everywhere. Why each default is what it is:
``README.md`` ("Settings") and ``docs/QUALITY.md``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from edgedeform.core.errors import SettingError, quoted


@dataclass(frozen=True)
class Setting:
    """One setting: its type, default, admissible range or choices, and meaning.

    ``low`` / ``high`` bound numbers; ``low_open`` makes the lower bound exclusive (a weight
    must be positive, not merely non-negative).
    """

    name: str
    group: str  # "graph" or "solver"
    kind: type  # int, float or str
    default: Any
    meaning: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False
    choices: tuple[str, ...] = ()

    def describe_range(self) -> str:
        if self.choices:
            return "one of " + ", ".join(self.choices)
        what = "an integer" if self.kind is int else "a finite number"
        low = "" if self.low is None else ("> " if self.low_open else "≥ ") + f"{self.low:g}"
        if self.low == 0 and self.low_open:
            what, low = "a positive finite number", ""
        high = "" if self.high is None else f"≤ {self.high:g}"
        return " ".join(x for x in (what, low, "and" if low and high else "", high) if x)

    def check(self, value: Any, source: str = "") -> Any:
        """The value as this setting's type, or SettingError naming the setting."""
        where = f"{source}: " if source else ""
        bad = SettingError(
            f'{where}"{self.name}" must be {self.describe_range()}, not {quoted(value)}.'
        )
        if self.kind is str:
            if not isinstance(value, str) or value not in self.choices:
                raise bad
            return value
        # Booleans are ints in Python but never a count or a weight here; 3.7 is not an int.
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise bad
        if self.kind is int:
            if isinstance(value, float) and not value.is_integer():
                raise bad
            if isinstance(value, float) and not math.isfinite(value):
                raise bad
            value = int(value)
        else:
            value = float(value)
            if not math.isfinite(value):
                raise bad
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            raise bad
        if self.high is not None and value > self.high:
            raise bad
        return value


WEIGHT_MODES = ("sumner", "uniform")
SAMPLING_MODES = ("collapse", "farthest")
BLENDING_MODES = ("euclidean", "graph")
# The energy's form (core.solver.energy): the scale-free means, or the paper's plain sums that
# sessions written before 2026-12-15 (commit 138e363) were solved with.
ENERGY_RULES = ("scale-free", "sums")
ECON_MODES = ("per-handle", "mean")
# How the collapse orders its collapses on a mesh over 50,000 vertices: threshold rounds on a
# locality-ordered copy (issue 20, 5-6x faster), or the exact greedy order of Eq. 2 throughout,
# which every session of versions 1 and 2 was built with (its key points; core.session_versions).
COLLAPSE_ORDERS = ("rounds", "exact")

SETTINGS: dict[str, Setting] = {
    s.name: s
    for s in (
        Setting("nodes", "graph", int, 200, "number of key points (graph nodes)", 4, 100_000),
        Setting("k", "graph", int, 6, "nearest nodes blended per vertex (Eq. 3)", 1, 32),
        Setting(
            "weights", "graph", str, "sumner",
            "blend weights: Sumner's (1 − d/d_max)² or the paper's equal 1/K",
            choices=WEIGHT_MODES,
        ),
        Setting(
            "sampling", "graph", str, "collapse",
            "where nodes go: the paper's edge-collapse key points or farthest-point sampling",
            choices=SAMPLING_MODES,
        ),
        Setting(
            "blending", "graph", str, "graph",
            "which nodes a vertex blends: nearest in space, or nearest along the graph",
            choices=BLENDING_MODES,
        ),
        Setting(
            "length_weight", "graph", float, 100.0,
            "α in the collapse cost ‖v − u‖ (λ_u + α); 0 is the paper's Eq. 2 exactly",
            0.0, 1e6,
        ),
        Setting(
            "collapse_order", "graph", str, "rounds",
            "the collapse's order on meshes over 50,000 vertices (smaller ones always take the "
            "exact one): threshold rounds, faster, or the exact greedy order of Eq. 2 (sessions "
            "of versions 1 and 2)",
            choices=COLLAPSE_ORDERS,
        ),
        Setting("w_reg", "solver", float, 10.0,
                "weight of E_reg (smoothness: mean relative strain of the edges)", 0.0, 1e12,
                low_open=True),
        Setting("w_rot", "solver", float, 1.0, "weight of E_rot (rigidity: mean over the nodes)",
                0.0, 1e12, low_open=True),
        Setting(
            "scale_rigidity", "solver", float, 1.0,
            "E_rot's uniform-scale part, relative to its shear part: 1 the paper's rotations, "
            "0 as-similar-as-possible (a node may grow or shrink, never shear)",
            0.0, 1e6,
        ),
        Setting(
            "w_con", "solver", float, 30000.0,
            "weight of the soft handles' E_con (per handle, or their mean: see econ)",
            0.0, 1e12, low_open=True,
        ),
        Setting(
            "energy", "solver", str, "scale-free",
            "the energy's form: scale-free means (E_reg as edge strain) or the paper's plain "
            "sums (sessions before 2026-12-15)",
            choices=ENERGY_RULES,
        ),
        Setting(
            "econ", "solver", str, "per-handle",
            "E_con's normalisation: a sum over the soft handles (a handle's pull does not depend "
            "on how many others exist) or the mean over them of version 1 sessions",
            choices=ECON_MODES,
        ),
        Setting(
            "epsilon", "solver", float, 1e-6, "Gauss–Newton tolerance ε (the stopping tests)",
            1e-15, 0.1,
        ),
        Setting(
            "max_iterations", "solver", int, 50, "Gauss–Newton iterations per solve at most",
            1, 10_000,
        ),
    )  # fmt: skip
}


def _checked(instance: Any, source: str = "") -> None:
    for f in fields(instance):
        value = SETTINGS[f.name].check(getattr(instance, f.name), source)
        object.__setattr__(instance, f.name, value)


def _from_mapping(cls: type, raw: Any, source: str, what: str):
    if not isinstance(raw, dict):
        raise SettingError(f'{source}: "{what}" must be an object.' if source else
                           f"{what} settings must be a mapping.")  # fmt: skip
    names = {f.name for f in fields(cls)}
    unknown = sorted(set(raw) - names)
    if unknown:
        where = f"{source}: " if source else ""
        raise SettingError(
            f"{where}unknown {what} setting {quoted(unknown[0])} "
            f'(known: {", ".join(sorted(names))}).'
        )
    values = {f.name: SETTINGS[f.name].check(raw[f.name], source) for f in fields(cls)
              if f.name in raw}  # fmt: skip
    return cls(**values)


def _default(name: str) -> Any:
    return SETTINGS[name].default


@dataclass(frozen=True)
class GraphOptions:
    """How the deformation graph is built from a mesh (``core.graph.build_graph``).

    nodes : int
        Number of key points; the paper uses 200.
    k : int
        Nearest nodes blended per vertex (Eq. 3–4).
    weights : {"sumner", "uniform"}
        Sumner's (1 − d/d_max)² weights or the paper's equal 1/K.
    sampling : {"collapse", "farthest"}
        Nodes from the paper's edge collapse, or Sumner's farthest-point sampling.
    blending : {"euclidean", "graph"}
        K nearest nodes in space (the paper), or among the graph neighbourhood of each vertex's
        owner node, so parts near in space but not along the surface do not drag each other.
    length_weight : float
        α in the collapse cost ‖v − u‖ (λ_u + α): 0 is the paper's cost; the default 100 makes
        the edge length dominant and λ_u break its near-ties (``docs/QUALITY.md``, issue 20).
    collapse_order : {"rounds", "exact"}
        On a mesh over 50,000 vertices, the collapse in threshold rounds on a locality-ordered
        copy, then the exact order (``core.collapse.greedy.simplify``), or the exact greedy
        order throughout (the key points of every version 1 and 2 session). Smaller meshes get
        the exact order either way.
    """

    nodes: int = _default("nodes")
    k: int = _default("k")
    weights: str = _default("weights")
    sampling: str = _default("sampling")
    blending: str = _default("blending")
    length_weight: float = _default("length_weight")
    collapse_order: str = _default("collapse_order")

    def __post_init__(self) -> None:
        _checked(self)

    @classmethod
    def from_dict(cls, raw: Any, source: str = "") -> GraphOptions:
        """From a mapping of some of the fields (others default); unknown keys are refused."""
        return _from_mapping(cls, raw, source, "graph")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class SolverOptions:
    """The energy and the Gauss–Newton loop (``core.solver``).

    w_reg, w_rot : float
        Weights of E_reg (mean relative strain over the edges) and E_rot (mean over the nodes),
        ``core.solver.energy``: scale-free, so they mean the same at any node count and size.
    scale_rigidity : float
        λ, the weight of E_rot's uniform-scale part 3 (s² − 1)² against its shear part (s² the
        mean squared column length of a node's R): 1 is the paper's E_rot, 0 lets a node scale
        uniformly at no cost (``core.solver.energy.rotation_energy``).
    w_con : float
        Weight of E_con (in units of the bounding-box diagonal).
    energy : {"scale-free", "sums"}
        The terms as means with E_reg relative to each edge's rest length, or the paper's plain
        sums (the energy of every session written before 2026-12-15).
    econ : {"per-handle", "mean"}
        E_con as a plain sum over the soft handles, each pulled with w_con however many others
        there are, or (version 1 sessions) their mean, w_con / h each.
    epsilon : float
        The paper's ε of the three stopping tests.
    max_iterations : int
        Gauss–Newton iterations per solve at most.
    """

    w_reg: float = _default("w_reg")
    w_rot: float = _default("w_rot")
    scale_rigidity: float = _default("scale_rigidity")
    w_con: float = _default("w_con")
    energy: str = _default("energy")
    econ: str = _default("econ")
    epsilon: float = _default("epsilon")
    max_iterations: int = _default("max_iterations")

    def __post_init__(self) -> None:
        _checked(self)

    @classmethod
    def from_dict(cls, raw: Any, source: str = "") -> SolverOptions:
        """From a mapping of some of the fields (others default); unknown keys are refused."""
        return _from_mapping(cls, raw, source, "solver")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def resolve_options(
    graph: GraphOptions | None = None, solver: SolverOptions | None = None, **settings: Any
) -> tuple[GraphOptions, SolverOptions]:
    """The two option objects, with any setting overridden by name.

    ``resolve_options(nodes=100, w_rot=2.0)`` is ``(GraphOptions(nodes=100),
    SolverOptions(w_rot=2.0))``; an unknown name is refused (SettingError).

    Examples
    --------
    >>> graph, solver = resolve_options(nodes=100, w_rot=2.0)
    >>> graph.nodes, graph.k, solver.w_rot
    (100, 6, 2.0)
    >>> resolve_options(knodes=3)
    Traceback (most recent call last):
    ...
    edgedeform.core.errors.SettingError: unknown setting "knodes" (known: nodes, k, ...).
    >>> GraphOptions(k=0)
    Traceback (most recent call last):
    ...
    edgedeform.core.errors.SettingError: "k" must be an integer ≥ 1 and ≤ 32, not 0.
    """
    graph = GraphOptions() if graph is None else graph
    solver = SolverOptions() if solver is None else solver
    unknown = sorted(set(settings) - set(SETTINGS))
    if unknown:
        raise SettingError(
            f'unknown setting {quoted(unknown[0])} (known: {", ".join(SETTINGS)}).'
        )
    by_group = {"graph": {}, "solver": {}}
    for name, value in settings.items():
        by_group[SETTINGS[name].group][name] = value
    if by_group["graph"]:
        graph = replace(graph, **by_group["graph"])
    if by_group["solver"]:
        solver = replace(solver, **by_group["solver"])
    return graph, solver


def settings_of(group: str) -> list[Setting]:
    """The settings of one group ("graph" or "solver"), in definition order."""
    return [s for s in SETTINGS.values() if s.group == group]


# Named presets: whole graph settings under one name (the studies, the README and users refer to
# these instead of spelling the fields out). ``DEFAULT`` is the measured default; ``PAPER`` the
# seed paper's method — its greedy edge-collapse key points with the exact cost of Eq. 2 (α = 0)
# in the exact greedy order (the rounds are our approximation for speed; they differ only on
# meshes over 50,000 vertices), equal 1/K weights and Euclidean K-nearest blending (K is not
# given by the paper: the default applies). ``dataclasses.replace(PAPER, nodes=100)`` changes
# one field.
DEFAULT = GraphOptions()
PAPER = GraphOptions(sampling="collapse", weights="uniform", blending="euclidean",
                     length_weight=0.0, collapse_order="exact")  # fmt: skip
PRESETS: dict[str, GraphOptions] = {"default": DEFAULT, "paper": PAPER}


def method_of(graph: GraphOptions) -> tuple[str, str, str, float | None]:
    """What decides a graph's method, not its size: (sampling, weights, blending, α), α None
    for farthest-point sampling (where the collapse cost is not used).

    >>> method_of(PAPER)
    ('collapse', 'uniform', 'euclidean', 0.0)
    >>> method_of(replace(PAPER, nodes=100)) == method_of(PAPER)
    True
    >>> method_of(DEFAULT)
    ('collapse', 'sumner', 'graph', 100.0)
    """
    alpha = graph.length_weight if graph.sampling == "collapse" else None
    return graph.sampling, graph.weights, graph.blending, alpha


def is_paper(graph: GraphOptions) -> bool:
    """True for the paper's method at any node count and K (``PAPER`` up to nodes and k)."""
    return method_of(graph) == method_of(PAPER)
