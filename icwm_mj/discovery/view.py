"""The discovery view: the minimal physical variables causal discovery runs on, chosen by schema
tags, and the way a mask over it extends to every model input and output.

* **view** (discovered and scored): dynamic state variables tagged position, velocity, heading,
  door (door *states*; door positions are fixed by the layout) or controller (hidden controller
  state that the dynamics carry, e.g. a PID integrator), plus every action component. A heading
  given as a ``.cos``/``.sin`` pair enters as its angle ``agent{i}.yaw`` (the hinge's physical
  state, unwrapped along each episode), and the pair is derived from it: the heading integrates
  the yaw rate additively (yaw' = yaw + ω dt), while on the components the rotation is a product
  (sin' = sin cos(ω dt) + cos sin(ω dt)): given sin, sin' depends on cos only through |cos| when
  the turn rate is symmetric, so sin' is independent of cos given sin and no CI test can find
  that edge (measured: docs/measurements.md, "Causal discovery").
* **derived** (left out of discovery and scoring): exact functions of view variables and of
  layout constants. Their definitions, by tag:

  - ``goal`` ``agent{i}.goal{j}.dx/dy = pos_i - goal_j`` (goals are static within an episode):
    computed from ``agent{i}.x`` / ``agent{i}.y``;
  - ``lidar`` ``agent{i}.lidarKK``: distance along a ray from agent i to the nearest other
    agent: computed from every agent's x and y;
  - ``relative`` ``rel.dx/dy = |x_0 - x_1|``, ``|y_0 - y_1|``: computed from every agent's x / y.

  Such columns break faithfulness (e.g. ``agent0.x - agent1.x = agent0.goal0.dx -
  agent1.goal0.dx`` exactly), so they never enter PCMCI+ or PC as variables. As *inputs* of a
  model they are gated by evidence (``DiscoveryView.tested``): each is tested on its own, given
  its sources, for every physical output (:func:`icwm_mj.discovery.study.derived_input_mask`);
  it never inherits its sources' p-values (a relative separation would open whenever a
  position drives anything, while the simulator never reads it).
* **static** (``dynamic=False``, e.g. a door's closed position): constant within a layout; no
  edges in or out.
* **thrust** (derived *action* columns, ``thrust=True``, the default; only where an agent has a
  heading and a ``forward`` action, i.e. two_door): the world-frame force of agent i,
  ``agent{i}.fx = forward · cos(yaw)``, ``agent{i}.fy = forward · sin(yaw)``. The simulator pushes
  an agent along its heading, a product of an action and a periodic function of the angle with no
  linear part when ``forward`` is symmetric about 0, so a partial correlation cannot see
  ``yaw -> v``; it can see ``fx -> vx``. The thrust columns are discovery variables (PCMCI+ gets
  them) but no model input: :func:`fold_thrust` gives each of ``forward`` and ``yaw`` the rows of
  the thrust columns computed from it (p = min), so a found ``fx -> vx`` opens ``forward -> vx``
  and ``yaw -> vx`` by definition. Graphs are scored on the folded mask (the raw view's inputs,
  which the ground truth measures). ``thrust=False`` is the raw view.

:func:`expand_mask` turns a mask over the view into one over the full model inputs (state
names + action names) x outputs (state names): a tested derived input takes its row from the
evidence mask it is given (``derived``); a heading component (cos/sin, a reparametrization of
the hinge angle, not an observation of something else) carries its angle's row; a derived
output d has the parents of what it is computed from (``Γ[i, d] = max_s Γ[i, s]``); static
variables get p = 1 (Γ ≈ 0) in both roles; thrust rows are folded into their sources first.
``inherit=True`` gives a tested input its sources'
row (p = min over them) instead: the old rule, kept to measure what the evidence changes.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from icwm_mj.envs.schema import Schema

from .mask import LaggedMask

__all__ = ["VIEW_TAGS", "DERIVED_TAGS", "DiscoveryView", "discovery_view", "expand_mask",
           "expand_matrix", "fold_thrust", "discretize"]

VIEW_TAGS = ("position", "velocity", "heading", "door", "controller")
DERIVED_TAGS = ("goal", "lidar", "relative")


@dataclass(frozen=True)
class DiscoveryView:
    """Which model variables discovery sees, and how the others follow from them.

    Attributes:
        state_names: view state variables, in schema order.
        action_names: every action component, in action-schema order.
        derived: derived state variable -> the view variables it is computed from.
        static: state variables fixed by the layout.
        all_state: every state variable (the model's outputs), in schema order.
        tags: view variable -> its schema tag (``action`` for actions).
        angles: view heading angle ``agent{i}.yaw`` -> its ``(cos, sin)`` state columns (the
            angle is computed from them, unwrapped along each episode; see :meth:`columns`).
        tested: derived inputs (tags :data:`DERIVED_TAGS`) whose gate comes from a test of the
            input itself given its sources, in schema order.
        thrust: derived action column ``agent{i}.fx`` / ``.fy`` -> ``(forward action, heading)``
            it is computed from (``forward · cos`` / ``forward · sin`` of the heading angle, or of
            the heading's cos / sin column itself under ``heading="components"``); empty in the
            raw view.
    """

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    derived: dict[str, tuple[str, ...]]
    static: tuple[str, ...]
    all_state: tuple[str, ...]
    tags: dict[str, str] = dataclasses.field(default_factory=dict)
    angles: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)
    tested: tuple[str, ...] = ()
    thrust: dict[str, tuple[str, str]] = dataclasses.field(default_factory=dict)

    @property
    def names(self) -> tuple[str, ...]:
        """The discovery variables: view states, actions, then the thrust columns (the columns
        handed to PCMCI+)."""
        return self.state_names + self.action_names + tuple(self.thrust)

    @property
    def raw_names(self) -> tuple[str, ...]:
        """View states then actions: the inputs graphs are scored on (thrust folded back)."""
        return self.state_names + self.action_names

    @property
    def inputs(self) -> tuple[str, ...]:
        """Full model inputs: every state variable then every action component."""
        return self.all_state + self.action_names

    def columns(self, episode: np.ndarray, names: Sequence[str], missing: float) -> np.ndarray:
        """The view's columns (``names`` order) of one episode whose columns are ``names``: a
        heading angle is ``atan2(sin, cos)`` unwrapped along the episode's observed steps (the
        hinge angle up to a multiple of 2π), ``missing`` where its components are; an angle
        column already among ``names`` is taken as it is."""
        pos = {n: k for k, n in enumerate(names)}
        absent = [n for n in self.names if n not in pos and n not in self.angles and n not in self.thrust]
        absent += [c for n in self.angles if n not in pos for c in self.angles[n] if c not in pos]
        if absent:
            raise KeyError(f"episodes lack discovery-view columns {absent}")
        ep = np.asarray(episode, dtype=np.float64)
        out = np.empty((ep.shape[0], len(self.names)))
        computed = []
        for k, n in enumerate(self.names):
            if n in pos:
                out[:, k] = ep[:, pos[n]]
                continue
            if n in self.thrust:
                computed.append(n)
                continue
            c, s = ep[:, pos[self.angles[n][0]]], ep[:, pos[self.angles[n][1]]]
            seen = (c != missing) & (s != missing)
            out[:, k] = missing
            out[seen, k] = np.unwrap(np.arctan2(s[seen], c[seen]))
        return self.with_thrust(out, missing, computed)

    def with_thrust(self, view_episode: np.ndarray, missing: float,
                    which: Sequence[str] | None = None) -> np.ndarray:
        """``view_episode`` (columns :attr:`names`) with its thrust columns (``which``, default all)
        recomputed from its own forward and heading columns (e.g. after observation noise on the
        heading: the thrust is what an observer computes from the heading it sees); ``missing``
        where either is. Modified in place and returned."""
        ix = {n: k for k, n in enumerate(self.names)}
        for n in (self.thrust if which is None else which):
            f, h = (view_episode[:, ix[q]] for q in self.thrust[n])
            if self.thrust[n][1] in self.angles:   # an angle: cos / sin of it
                h = np.where(h == missing, missing, (np.cos if n.endswith(".fx") else np.sin)(h))
            seen = (f != missing) & (h != missing)
            view_episode[:, ix[n]] = np.where(seen, f * h, missing)
        return view_episode

    def sources(self, name: str) -> tuple[str, ...]:
        """The view variables behind model variable ``name`` (itself for a view variable)."""
        if name in self.derived:
            return self.derived[name]
        if name in self.thrust:
            return self.thrust[name]
        if name in self.static:
            return ()
        if name in self.state_names or name in self.action_names:
            return (name,)
        raise KeyError(f"{name!r}: not a variable of this view's schemas")


def discovery_view(schema: Schema, action_schema: Schema, *, heading: str = "angle",
                   thrust: bool = True) -> DiscoveryView:
    """The discovery view of an env's state and action schemas (see the module doc).

    ``heading="angle"`` (default) puts an agent's heading into the view as its yaw angle
    ``agent{i}.yaw`` (the hinge's physical state, computed from the ``.cos``/``.sin`` pair, which
    become derived from it); ``"components"`` keeps the cos/sin columns themselves.
    ``thrust=True`` (default; the physical view) adds each headed agent's world-frame thrust
    ``agent{i}.fx/fy`` as derived action columns (an env without a heading and a ``forward``
    action gets none); ``False`` is the raw view.
    """
    if heading not in ("angle", "components"):
        raise ValueError(f"heading: expected 'angle' or 'components', got {heading!r}")
    view, derived, static, angles, tested = [], {}, [], {}, []
    positions = [v for v in schema if v.tag == "position" and v.dynamic and v.agent is not None]
    names_all = set(schema.names)
    for v in schema:
        head, _, comp = v.name.rpartition(".")
        pair = (f"{head}.cos", f"{head}.sin")
        if (heading == "angle" and v.dynamic and v.tag == "heading" and comp in ("cos", "sin")
                and set(pair) <= names_all):
            yaw = f"{head}.yaw"
            if yaw not in angles:
                angles[yaw] = pair
                view.append(yaw)
            derived[v.name] = (yaw,)
            continue
        if not v.dynamic:
            static.append(v.name)
        elif v.tag in VIEW_TAGS:
            view.append(v.name)
        elif v.tag == "goal":
            axis = v.name.rsplit(".", 1)[1]            # dx / dy
            src = f"agent{v.agent}.{axis[1:]}"
            derived[v.name] = (src,)
            tested.append(v.name)
        elif v.tag == "lidar":
            derived[v.name] = tuple(p.name for p in positions)
            tested.append(v.name)
        elif v.tag == "relative":
            axis = v.name.rsplit(".", 1)[1][1:]        # rel.dx -> x
            derived[v.name] = tuple(p.name for p in positions if p.name.endswith("." + axis))
            tested.append(v.name)
        else:
            raise ValueError(f"schema variable {v.name!r}: tag {v.tag!r} has no discovery-view rule "
                             f"(view tags {VIEW_TAGS}, derived tags {DERIVED_TAGS})")
    names = set(view)
    for d, src in derived.items():
        missing = [s for s in src if s not in names]
        if missing or not src:
            raise ValueError(f"derived variable {d!r}: its sources {missing or src} are not in the view")
    tags = {v.name: v.tag for v in schema if v.name in names}
    tags.update({yaw: "heading" for yaw in angles})
    tags.update({a: "action" for a in action_schema.names})
    force = {}
    if thrust:
        for a in action_schema.names:
            agent, _, label = a.rpartition(".")
            if label != "forward":
                continue
            if f"{agent}.yaw" in angles:
                force[f"{agent}.fx"] = (a, f"{agent}.yaw")
                force[f"{agent}.fy"] = (a, f"{agent}.yaw")
            elif {f"{agent}.cos", f"{agent}.sin"} <= names:
                force[f"{agent}.fx"] = (a, f"{agent}.cos")
                force[f"{agent}.fy"] = (a, f"{agent}.sin")
        clash = sorted(set(force) & (names_all | set(action_schema.names)))
        if clash:
            raise ValueError(f"thrust columns {clash}: already variables of the schemas")
        tags.update({f: "action" for f in force})
    return DiscoveryView(tuple(view), tuple(action_schema.names), derived, tuple(static),
                         tuple(schema.names), tags, angles, tuple(tested), force)


def discretize(episodes: Sequence[np.ndarray], view: DiscoveryView, *, cell: float,
               threshold_actions: Sequence[str] = (), missing: float = -99.0) -> list[np.ndarray]:
    """The discretized discovery view (for G²), as MiniGrid sees the scene: columns in
    ``view.names`` order, integer levels, ``missing`` entries kept.

    * position: the grid cell index ``floor(x / cell)``;
    * heading (cos, sin): ``round(.)`` in {-1, 0, 1} (with both, one of 8 directions);
    * velocity / controller: terciles of the observed values (slow back, ~still, forward);
    * door: its state (0 closed, 1 open);
    * action: ``u < -1/3``, middle, ``u > 1/3``; a threshold action (``interact``): ``u > 0``.
    """
    flat = np.concatenate(list(episodes), axis=0)
    rules = []
    for k, name in enumerate(view.names):
        tag = view.tags.get(name)
        label = name.rsplit(".", 1)[-1]
        obs = flat[:, k][flat[:, k] != missing]
        if tag == "position":
            rules.append(lambda x: np.floor(x / cell))
        elif tag == "heading" and name in view.angles:     # one of 8 directions
            rules.append(lambda x: np.mod(np.round(x / (np.pi / 4)), 8))
        elif tag == "heading":
            rules.append(np.round)
        elif tag in ("velocity", "controller"):
            lo, hi = np.quantile(obs, [1 / 3, 2 / 3]) if obs.size else (0.0, 0.0)
            rules.append(lambda x, lo=lo, hi=hi: np.digitize(x, [lo, hi]).astype(float))
        elif tag == "door":
            rules.append(lambda x: np.round(x))
        elif tag == "action" and label in threshold_actions:
            rules.append(lambda x: (x > 0).astype(float))
        elif tag == "action":
            rules.append(lambda x: np.digitize(x, [-1 / 3, 1 / 3]).astype(float))
        else:
            raise ValueError(f"discretize: no rule for {name!r} (tag {tag!r})")
    out = []
    for ep in episodes:
        d = np.empty_like(ep, dtype=np.float64)
        for k, rule in enumerate(rules):
            x = ep[:, k]
            miss = x == missing
            d[:, k] = np.where(miss, missing, rule(np.where(miss, 0.0, x)))
        out.append(d)
    return out


def expand_matrix(values: np.ndarray, view_inputs: Sequence[str], view_outputs: Sequence[str],
                  view: DiscoveryView, *, fill: float, reduce=np.minimum,
                  rows: dict[str, np.ndarray] | None = None) -> np.ndarray:
    """(n_inputs, n_outputs) over ``view.inputs`` x ``view.all_state`` from a matrix over the
    view: each entry reduces (``reduce``, default min: for p-values) over the sources of its
    input and of its output; entries without sources are ``fill``. ``rows`` gives an input's
    row over ``view_outputs`` directly (a tested derived input) instead of its sources' rows."""
    vi = {n: k for k, n in enumerate(view_inputs)}
    vo = {n: k for k, n in enumerate(view_outputs)}
    m = np.asarray(values, dtype=np.float64)
    rows = rows or {}
    out = np.full((len(view.inputs), len(view.all_state)), float(fill))
    col_src = [[vo[s] for s in view.sources(o) if s in vo] for o in view.all_state]
    for a, name in enumerate(view.inputs):
        if name in rows:
            r = np.asarray(rows[name], dtype=np.float64)
        else:
            src = [vi[s] for s in view.sources(name) if s in vi]
            if not src:
                continue
            r = reduce.reduce(m[src], axis=0)          # (n_view_outputs,)
        for b, cols in enumerate(col_src):
            if cols:
                out[a, b] = reduce.reduce(r[cols])
    return out


def fold_thrust(mask: LaggedMask, view: DiscoveryView) -> LaggedMask:
    """A mask over the view's inputs (``view.names``, thrust columns among them) folded onto the
    raw view's (``view.raw_names``): each source of a thrust column (its ``forward`` action and its
    heading) takes, per output, the smallest p of its own row and of the rows of the thrust columns
    computed from it (``fx = forward · cos yaw`` acts on vx -> so do forward and yaw). A mask
    without thrust rows is returned as it is (rows reordered to ``view.raw_names`` if needed)."""
    if not any(n in view.thrust for n in mask.inputs):
        return mask
    ix = {n: k for k, n in enumerate(mask.inputs)}
    p = np.asarray(mask.p_values, dtype=np.float64)
    rows = []
    for n in view.raw_names:
        via = [ix[t] for t, src in view.thrust.items() if n in src and t in ix]
        rows.append(np.min(p[[ix[n], *via]], axis=0))
    return LaggedMask.from_p_values(view.raw_names, mask.outputs, np.array(rows), mask.alpha, mask.kappa, mask.eps,
                                    mask.lag)


def expand_mask(mask: LaggedMask, view: DiscoveryView, derived: LaggedMask | None = None, *,
                inherit: bool = False) -> LaggedMask:
    """The world-model mask over the full inputs x outputs from a mask over the view (with or
    without its thrust rows: they are folded into forward and the heading first, :func:`fold_thrust`).

    ``derived``: the evidence for the tested derived inputs (rows ``view.tested`` or a superset,
    columns ``mask.outputs``), e.g. :func:`icwm_mj.discovery.study.derived_input_mask` or a ground
    truth's rows; a tested input it lacks is an error unless ``inherit`` (sources' p, the old rule).
    """
    mask = fold_thrust(mask, view)
    rows = {}
    if not inherit:
        have = set(derived.inputs) if derived is not None else set()
        lacking = [d for d in view.tested if d not in have]
        if lacking:
            raise ValueError(f"derived: no evidence for the derived inputs {lacking} (pass their own "
                             f"test, or inherit=True for their sources' p-values)")
        if view.tested:
            if tuple(derived.outputs) != tuple(mask.outputs):
                raise ValueError(f"derived.outputs: expected the view mask's outputs {mask.outputs}, "
                                 f"got {derived.outputs}")
            rows = {d: derived.p_values[derived.inputs.index(d)] for d in view.tested}
    p = expand_matrix(mask.p_values, mask.inputs, mask.outputs, view, fill=1.0, rows=rows)
    return LaggedMask.from_p_values(view.inputs, view.all_state, p, mask.alpha, mask.kappa, mask.eps, mask.lag)
