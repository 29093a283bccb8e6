"""The closed loop of the paper's Algorithm 2: perception -> controller -> simulator -> rulebook.

Data flow, per step t (`Episode.step`):
  1. the camera frame s_t (`Episode.observe`, rendered at the current state),
  2. the perceived environment e_t: 3D boxes from any perception (ground truth when None),
  3. u_t = book.control(perceived state): the controller declared in the rule file, read through
     schema.boxes_to_state exactly as the rules read the real objects,
  4. x_t = (ego.v, ego.a = u_t, ground-truth objects, each slot's `obj.id`) appended to the realization
     and fed to the rule file's online monitor (`rulebook.monitor`), which returns each rule's violation
     as soon as it is decided: x_t's own for a rule without future operators, x_{t-H} for a rule that
     looks H steps ahead (`Episode.pending` / `violations` judge the last H states at the episode's end,
     with the trace-end semantics),
  5. one simulator step of dt = book.params["dt"]: the ego moves with kinematics.advance (exact
     constant acceleration, stops and stays stopped), traffic with its autopilot.
So the realization pairs each state with the action taken in it, and all N = steps states, x_0
included, are scored (docs/world.md). `obj.id` is the object's index in the scenario's spawns: stable
across steps while the slots are re-sorted every step, so a temporal operator on `o.<field>` follows
the object. Online == offline: `violations()` equals `book.score(timed_realization())` (tested).

A collision ends the episode: `contact_states` is the one definition (a state in which some object of
O, obj.in_path, has obj.d < COLLISION_GAP = 0: the ego's front has reached its rear). The contact state
is recorded and scored, `Episode.collision` holds its step and impact speed, and the episode takes no
further step (`Episode.done`; `step_lockstep` skips it). Each frame also carries the radar scan
(perception/radar.py) and the ego's odometry of the same instant, for perception/tracker.py.

A scenario may carry its own speed limit (`Scenario.v_lim`, the highway families): the episode then
runs the rule book re-parameterized with it (`scenario_book`), for the controller and the scores alike.

`Episode` is the stepping API (lockstep rollouts step several episodes and batch their perception);
`run_episode` is the whole loop for one episode. No rule or controller logic lives here: the rule
file decides both the command and the violations.
"""

from __future__ import annotations

import dataclasses
import zlib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from rulebook.api import Rulebook, aggregate_realization
from rulebook.api import monitor as rule_monitor
from rulebook.errors import RulebookError
from rulebook.world import required_fields
from safeperc.perception.radar import RadarSpec, scan
from safeperc.world.camera import CameraSpec, Frame, VisibleTruth, make_frame
from safeperc.world.kinematics import advance
from safeperc.world.maps import get_map, lane_center
from safeperc.world.scenarios import EGO_LENGTH, Scenario, make_scenario
from safeperc.world.scene import Scene
from safeperc.world.schema import Box3D, LaneFrame, in_path, slot_order, stack_states, world_state
from safeperc.world.traffic import Traffic

DEFAULT_MAX_OBJECTS = 16
QUEUE_STATES = 256  # states stepped with score=False fed to the monitor at once, at the latest
COLLISION_GAP: float = 0.0  # m: obj.d below this for an object of O is contact (the ego's front at its rear)
Perception = Callable[[Frame], Sequence[Box3D]]


class RuleBook(Protocol):
    """What the loop needs of a `rulebook.Rulebook`."""

    rule_names: tuple[str, ...]
    rules: tuple[Any, ...]  # the rules' IR (each with `.over`: "sum" | "max"), in rule_names' order
    params: dict[str, float]

    def score(self, world: Mapping[str, Any]) -> np.ndarray: ...

    def control(self, world: Mapping[str, Any]) -> np.ndarray: ...


class EpisodeOver(RuntimeError):
    """Raised when an episode that has ended (a collision) is stepped again."""


def contact_states(world: Mapping[str, np.ndarray]) -> np.ndarray:
    """Which states are contact states: some valid in-path object with obj.d < COLLISION_GAP.

    The one definition of a collision (the loop, the env, the evaluation call it). `world` is a
    realization (obj.* of shape (N, M)) -> (N,) bool, or one state (obj.* (M,)) -> () bool.
    """
    hit = (np.asarray(world["obj.d"]) < COLLISION_GAP) & np.asarray(world["obj.in_path"], dtype=bool)
    if "obj.valid" in world:
        hit &= np.asarray(world["obj.valid"], dtype=bool)
    return hit.any(axis=-1)


def collided(realization: Mapping[str, np.ndarray]) -> bool:
    """Whether some state of the realization is a contact state (`contact_states`)."""
    return bool(contact_states(realization).any())


@dataclass(frozen=True)
class Collision:
    """The contact state of an episode (its last state)."""

    step: int  # index of the contact state in the realization
    impact_speed: float  # the ego's speed in that state (m/s): r1 scores its square
    closing_speed: float  # ego speed minus the speed along the lane of the object it hit (m/s)
    object_class: int  # class index of that object (the contacted one with the smallest obj.d)


def first_collision(realization: Mapping[str, np.ndarray], classes: Sequence[int] | None = None) -> Collision | None:
    """The first contact state of a realization as a `Collision` (None when there is none)."""
    states = np.flatnonzero(contact_states(realization))
    if len(states) == 0:
        return None
    t = int(states[0])
    d = np.where(np.asarray(realization["obj.in_path"][t], dtype=bool), realization["obj.d"][t], np.inf)
    k = int(np.argmin(d))
    v = float(realization["ego.v"][t])
    cls = -1 if classes is None else int(classes[k])
    return Collision(t, v, v - float(realization["obj.v"][t][k]), cls)


def _with_speed_limit(book: RuleBook, v_lim: float) -> RuleBook:
    if hasattr(book, "with_params"):
        return book.with_params({"v_lim": v_lim})  # type: ignore[attr-defined]
    # a frozen dataclass of rule books (rl.books.ClosedLoopBook: reward + controller): each member
    # that has a v_lim gets the scenario's
    changes = {f.name: getattr(book, f.name).with_params({"v_lim": v_lim})
               for f in dataclasses.fields(book)  # type: ignore[arg-type]
               if hasattr(getattr(book, f.name), "with_params") and "v_lim" in getattr(book, f.name).params}
    return dataclasses.replace(book, **changes)  # type: ignore[type-var]


def _reparameterizable(book: RuleBook) -> bool:
    return hasattr(book, "with_params") or (
        dataclasses.is_dataclass(book)
        and any(hasattr(getattr(book, f.name), "with_params") for f in dataclasses.fields(book)))


def scenario_book(book: RuleBook, scenario: Scenario, books: dict[float, RuleBook] | None = None) -> RuleBook:
    """The rule book an episode of `scenario` runs: `book`, or `book` at the scenario's own v_lim.

    `books`: the caller's cache of `book`'s re-parameterized copies by v_lim (an `Episode` owns one, so
    resets reuse a compiled copy); without it a fresh copy is made (about 6 ms: compiled on first use)."""
    if scenario.v_lim is None or float(book.params.get("v_lim", np.nan)) == scenario.v_lim:
        return book
    if not _reparameterizable(book):
        raise ValueError(f"scenario {scenario.family!r} drives at v_lim = {scenario.v_lim:g} m/s, but this rule "
                         f"book ({type(book).__name__}) has no with_params() to set its v_lim")
    v_lim = float(scenario.v_lim)
    if books is None:
        return _with_speed_limit(book, v_lim)
    if v_lim not in books:
        books[v_lim] = _with_speed_limit(book, v_lim)
    return books[v_lim]


@dataclass(frozen=True)
class StepRecord:
    """What one step of the loop produced."""

    state: dict[str, np.ndarray]  # x_t: ego.v, ego.a (0-d) and the ground-truth obj.* (M,)
    perceived_state: dict[str, np.ndarray]  # the same schema built from the perceived boxes
    perceived: tuple[Box3D, ...]  # e_t
    command: float  # u_t (m/s^2)
    # (K,) each rule's violation decided at this step: x_t's for a rule with no future operator; for one
    # that looks H steps ahead, x_{t-H}'s (0 while t < H). None when stepped with score=False.
    violations: np.ndarray | None
    ids: np.ndarray | None = None  # (M,) obj.id of each slot of `state` (-1: padding)
    decided: dict[str, np.ndarray] | None = None  # rule -> the steps whose violation was decided now


class Episode:
    """One scenario in its own PyBullet scene, stepped by the caller.

    `observe()` renders the current frame; `step(boxes)` applies the controller to the perceived
    boxes (None = ground truth) and advances the world one dt.
    """

    def __init__(self, book: RuleBook, scenario: Scenario, camera: CameraSpec | None = None,
                 fog: float = 0.0, max_objects: int = DEFAULT_MAX_OBJECTS, radar: RadarSpec | None = None,
                 end_on_collision: bool = True) -> None:
        self.base_book = book
        self._books: dict[float, RuleBook] = {}  # base_book at each scenario speed limit met (scenario_book)
        self.book = scenario_book(book, scenario, self._books)
        self.radar = radar or RadarSpec()
        self.end_on_collision = end_on_collision
        self.camera = camera or CameraSpec()
        self.fog = float(fog)
        self.max_objects = max_objects
        self.dt = float(book.params["dt"])
        self.scenario = scenario
        self.map = get_map(scenario.map_name)
        self.scene = Scene(self.map)
        self.lane = LaneFrame(self.map.lane_width, EGO_LENGTH)
        self._traffic: Traffic | None = None
        self._restart(scenario)

    # ------------------------------------------------------------------ lifecycle
    def reset(self, scenario: Scenario | None = None) -> Frame:
        """Restart from `scenario` (default: the current one, same map or not); returns the first frame."""
        self._restart(scenario or self.scenario)
        return self.observe()

    def _restart(self, scenario: Scenario) -> None:
        if scenario.map_name != self.map.name:
            self.scene.close()
            self.map = get_map(scenario.map_name)
            self.scene = Scene(self.map)
            self.lane = LaneFrame(self.map.lane_width, EGO_LENGTH)
            self._traffic = None
        if self._traffic is not None:
            for body in self._traffic.body_ids:
                self.scene.remove(body)
        self.scenario = scenario
        self.book = scenario_book(self.base_book, scenario, self._books)
        self._traffic = Traffic(scenario.spawns, self.scene)
        # the radar's noise: its own stream, seeded by the scenario (the same episode, the same noise)
        self._radar_rng = np.random.default_rng([int(scenario.seed), zlib.crc32(scenario.family.encode()),
                                                 zlib.crc32(scenario.map_name.encode()), 0x52414441])
        self.collision: Collision | None = None
        self.ego_front_x = 0.0
        self.ego_y = lane_center(self.map, scenario.ego_lane)
        self.ego_v = float(scenario.ego_speed)
        self.t = 0
        self.records: list[StepRecord] = []
        self._frame: Frame | None = None
        self._truth: tuple[Box3D, ...] | None = None  # this step's true boxes (observe and apply both need them)
        self._monitor: Any = None  # the online monitor of this episode's book (created at the first step)
        self._offline: str | None = None  # why this book is scored offline instead (the monitor refused it)
        # (capacity, K): row t holds each rule's violation of x_t once decided (NaN until then)
        self._scores = np.full((0, len(self.book.rule_names)), np.nan)
        self._n = 0  # states scored (rows of _scores in use)
        self._queue: list[dict[str, np.ndarray]] = []  # states stepped with score=False, not yet fed
        self.flushed = False  # `flush()` ended the scoring: no further step

    def close(self) -> None:
        self.scene.close()

    def __enter__(self) -> Episode:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ sensing
    def true_boxes(self) -> tuple[Box3D, ...]:
        """Ground-truth 3D boxes of every actor now, in the ego frame, in spawn order."""
        assert self._traffic is not None
        if self._truth is None:
            self._truth = tuple(self._traffic.boxes(self.ego_front_x, self.ego_y))
        return self._truth

    def observe(self) -> Frame:
        """The camera frame at the current state (rendered once per step)."""
        if self._frame is None:
            assert self._traffic is not None
            boxes = self.true_boxes()
            truths = [VisibleTruth(body, box, in_path(box, self.lane))
                      for body, box in zip(self._traffic.body_ids, boxes)]
            rgb, depth, seg = self.scene.render(self.camera, self.ego_front_x, self.ego_y)
            radar = scan(self.radar, boxes, self._traffic.lateral, self.ego_v, self._radar_rng)
            self._frame = make_frame(rgb, depth, seg, truths, self.camera, self.fog, self.map.sky_color,
                                     radar=radar, ego_v=self.ego_v, odometry=self.ego_front_x)
        return self._frame

    @property
    def done(self) -> bool:
        """The episode has ended: its last state was a contact state (and end_on_collision is set)."""
        return self.collision is not None

    # ------------------------------------------------------------------ acting
    def perceive(self, perceived: Sequence[Box3D] | None = None) -> tuple[tuple[Box3D, ...], dict]:
        """(e_t, the controller's world state built from it); None means ground truth."""
        seen = tuple(self.true_boxes() if perceived is None else perceived)
        return seen, world_state(self.ego_v, 0.0, seen, self.lane, self.max_objects)

    def step(self, perceived: Sequence[Box3D] | None = None, score: bool = True) -> StepRecord:
        """Control on `perceived` (None: ground truth), record x_t and feed it to the online monitor, advance
        by dt. score=True: the record holds the violations decided at this step; score=False: x_t waits in
        a queue and reaches the monitor with the next states in one call (`violations()`), which is cheaper."""
        seen, perceived_state = self.perceive(perceived)
        command = float(self.book.control(stack_states([perceived_state]))[0])
        return self.apply(command, seen, perceived_state, score)

    def apply(self, command: float, seen: tuple[Box3D, ...], perceived_state: dict,
              score: bool = True) -> StepRecord:
        """Second half of `step`, for callers that computed the command themselves (`step_lockstep`)."""
        assert self._traffic is not None
        if self.done:
            raise EpisodeOver(f"the episode ended with a collision at step {self.collision.step}; reset() it")
        if self.flushed:
            raise EpisodeOver("the episode's scores were flushed at its last step (flush()); reset() it")
        truth = self.true_boxes()
        slots = slot_order(truth, self.lane, self.max_objects)  # the boxes of `state`'s slots
        state = world_state(self.ego_v, command, truth, self.lane, self.max_objects, slots)
        ids = np.full(self.max_objects, -1, dtype=np.int64)
        ids[:len(slots)] = slots  # a box's index in the spawn order is the object's identity
        self._ensure_monitor()
        if score and self._offline is not None:
            raise ValueError(f"no per-step scores for this rule file ({self._offline}): step with score=False "
                             "and score the realization with violations()")
        decided = self._score_online(state, ids, now=score)
        violations = None
        if score:  # each rule's latest decided step (x_t's, or x_{t-H}'s for a rule looking H ahead)
            latest = np.array([steps[-1] if len(steps) else -1 for steps in decided.values()], dtype=np.int64)
            k = np.flatnonzero(latest >= 0)
            violations = np.zeros(len(latest))
            violations[k] = self._scores[latest[k], k]
        record = StepRecord(state, perceived_state, seen, command, violations, ids, decided if score else None)
        self.records.append(record)
        if self.end_on_collision and contact_states(state):
            hit = first_collision(stack_states([state]), [truth[i].cls for i in slots])
            assert hit is not None
            self.collision = dataclasses.replace(hit, step=self.t)
        distance, v_next = advance(self.ego_v, command, self.dt)
        self.ego_front_x += float(distance)
        self.ego_v = float(v_next)
        self._traffic.step(self.dt, self.map.lane_width / 2)
        self.t += 1
        self._frame, self._truth = None, None
        return record

    # ------------------------------------------------------------------ online scoring
    def _score_online(self, state: dict, ids: np.ndarray, now: bool) -> dict[str, np.ndarray]:
        """Feed x_t to the monitor; store and return what it decided (rule -> steps, in rule order). Without
        `now` (a step with score=False) the state waits in a queue and is fed with the next ones in one
        `extend` call (the same values, one evaluation for many states) when a value is asked for."""
        names = tuple(self.book.rule_names)
        if self._n == len(self._scores):  # grow by doubling: amortized O(1) per step
            self._scores = np.concatenate([self._scores, np.full((max(self._n, 64), len(names)), np.nan)])
        row, self._n = self._n, self._n + 1
        if self._offline is not None:
            return {name: np.zeros(0, dtype=np.int64) for name in names}
        if self._monitor is None:  # a book without a Rulebook to monitor: each state alone (no time)
            self._scores[row] = np.asarray(self.book.score(stack_states([state])), dtype=np.float64)[0]
            return {name: np.array([row]) for name in names}
        keep = required_fields(self._monitor.book.program)
        world = {k: np.asarray(v)[None] for k, v in state.items() if k in keep}  # (1, ...): one run
        world["obj.id"] = ids[None]
        self._queue.append(world)
        if now or len(self._queue) >= QUEUE_STATES:
            return self._drain()
        return {}

    def _ensure_monitor(self) -> None:
        if self._monitor is None and self._offline is None:
            try:
                self._monitor = _online_monitor(self.book, self.dt)
            except RulebookError as e:  # a rule reading the whole past has no bounded online memory
                self._offline = str(e)

    def _drain(self) -> dict[str, np.ndarray]:
        """Feed the queued states to the monitor (one evaluation) and store what it decides."""
        if self._monitor is None or not self._queue:
            return {name: np.zeros(0, dtype=np.int64) for name in self.book.rule_names}
        queued, self._queue = self._queue, []
        return self._store(self._monitor.extend(queued))

    def _store(self, decided: Mapping[str, Any]) -> dict[str, np.ndarray]:
        out = {}
        for k, name in enumerate(self.book.rule_names):
            got = decided.get(name)
            steps = np.zeros(0, dtype=np.int64) if got is None else np.asarray(got.samples, dtype=np.int64)
            if got is not None:
                self._scores[steps, k] = got.values[:, 0]
            out[name] = steps
        return out

    def pending(self) -> np.ndarray:
        """(N, K): every step's violation, the steps the monitor has not decided yet (the last H of a rule
        looking H ahead) judged as if the episode ended now (trace-end semantics); the episode goes on."""
        if self._offline is not None:
            if not self.records:
                return np.zeros((0, len(self.book.rule_names)))
            return np.asarray(self.book.score(self.timed_realization()), dtype=np.float64)
        self._drain()
        out = self._scores[:self._n].copy()
        if self._monitor is not None and not self.flushed:
            open_ = self._monitor.pending()
            for k, name in enumerate(self.book.rule_names):
                if name in open_:
                    out[np.asarray(open_[name].samples, dtype=np.int64), k] = open_[name].values[:, 0]
        return out

    def flush(self) -> dict[str, np.ndarray]:
        """End the episode's scoring: decide the steps still open (rule -> those steps; their values are in
        `violations()`). The environment calls this at its last step; where a rule looks ahead (steps were
        open), the episode takes no step after it."""
        self._drain()
        none = {name: np.zeros(0, dtype=np.int64) for name in self.book.rule_names}
        if self.flushed or self._monitor is None or max(self._monitor.horizon.values(), default=0) == 0:
            return none  # nothing open (no rule looks ahead): the episode may go on being stepped
        self.flushed = True
        return self._store(self._monitor.finish())

    # ------------------------------------------------------------------ results
    def realization(self) -> dict[str, np.ndarray]:
        """x_0..x_{t-1} as the rulebook world dict: ego.* (N,), obj.* (N, M)."""
        if not self.records:
            raise ValueError("the episode has not been stepped yet")
        return stack_states([r.state for r in self.records])

    def timed_realization(self) -> dict[str, np.ndarray]:
        """`realization()` with its time axis (`time.t` = k dt, one `time.episode`) and each slot's `obj.id`
        (the object's index in the spawn order, stable while slots are re-sorted every step): the offline
        view of what the monitor scored online."""
        world = self.realization()
        n = len(self.records)
        world["time.t"] = np.arange(n) * self.dt
        world["time.episode"] = np.zeros(n, dtype=np.int64)
        world["obj.id"] = np.stack([r.ids for r in self.records])
        return world

    def violations(self) -> np.ndarray:
        """(N, K) per-step violations of x_0..x_{t-1}, from the online monitor: the steps it has decided,
        and the last H of a rule looking H steps ahead judged at the episode's end (`pending`). Equal to
        `book.score(timed_realization())` (online == offline)."""
        return self.pending()


def step_lockstep(episodes: Sequence[Episode], perceived: Sequence[Sequence[Box3D] | None],
                  score: bool = False) -> list[StepRecord | None]:
    """Step several episodes of one rule book together: one batched book.control call per speed limit.

    For lockstep rollouts (RL): perceive the episodes' frames in one batch, then call this. Episodes
    that have ended (`Episode.done`, a collision) are not stepped: their entry in the result is None.
    """
    if len(episodes) != len(perceived):
        raise ValueError(f"{len(episodes)} episodes but {len(perceived)} perceived environments")
    if not episodes:
        return []
    base = episodes[0].base_book
    if any(ep.base_book is not base or ep.max_objects != episodes[0].max_objects for ep in episodes):
        raise ValueError("lockstep episodes must share one rule book and one max_objects")
    live = [i for i, ep in enumerate(episodes) if not ep.done]
    views = {i: episodes[i].perceive(perceived[i]) for i in live}
    commands: dict[int, float] = {}
    groups: dict[float | None, list[int]] = {}
    for i in live:  # one base book: the episodes of one scenario speed limit run one book (scenario_book)
        groups.setdefault(episodes[i].scenario.v_lim, []).append(i)
    for members in groups.values():
        out = episodes[members[0]].book.control(stack_states([views[i][1] for i in members]))
        commands.update({i: float(u) for i, u in zip(members, out)})
    records: list[StepRecord | None] = [None] * len(episodes)
    for i in live:
        records[i] = episodes[i].apply(commands[i], views[i][0], views[i][1], score)
    return records


def _online_monitor(book: RuleBook, dt: float) -> Any:
    """The online monitor of the rules `book` scores: a `rulebook.Rulebook`'s own, or that of the book's
    `scoring_book` (rl.books.ClosedLoopBook: its reward file); None for a book that offers neither."""
    scoring = book if isinstance(book, Rulebook) else getattr(book, "scoring_book", None)
    return rule_monitor(scoring, dt) if isinstance(scoring, Rulebook) else None


@dataclass(frozen=True)
class EpisodeResult:
    """Everything one closed-loop episode produced (N = steps)."""

    scenario: Scenario
    rule_names: tuple[str, ...]
    overs: tuple[str, ...]  # each rule's aggregation over the realization ("sum" | "max"), as the file says
    images: np.ndarray  # (N, H, W, 3) uint8 camera frames s_t (fogged); (0, H, W, 3) when not rendered
    frames: tuple[Frame, ...]  # the full sensor records (empty when not rendered or not kept)
    perceived: tuple[tuple[Box3D, ...], ...]  # e_t per step
    realization: dict[str, np.ndarray]  # x_t: ego.* (N,), obj.* (N, M), ground truth
    perceived_realization: dict[str, np.ndarray]  # the controller's view of each state
    commands: np.ndarray  # (N,) u_t
    violations: np.ndarray  # (N, K) per-step, per-rule violations of x_t
    collision: Collision | None = None  # the contact state that ended the episode (N < steps then)

    @property
    def totals(self) -> dict[str, float]:
        """Each rule's realization score, aggregated as the rule says (sum, or max for `over max`):
        rulebook's own aggregation, so it equals `book.total(realization)`."""
        totals = aggregate_realization(np.asarray(self.violations, dtype=np.float64), self.overs)
        return {name: float(totals[k]) for k, name in enumerate(self.rule_names)}


def ground_truth(frame: Frame) -> None:
    """The perfect perception: returning None tells `Episode.step` to use every actor's true box."""
    return None


def blind(frame: Frame) -> list[Box3D]:
    """A perception that sees nothing."""
    return []


def run_episode(book: RuleBook, scenario: Scenario | str, perception: Perception | Literal["ground_truth"]
                = "ground_truth", map_name: str = "train", seed: int = 0, fog: float = 0.0, steps: int = 100,
                camera: CameraSpec | None = None, render: bool = True, keep_frames: bool = False,
                max_objects: int = DEFAULT_MAX_OBJECTS) -> EpisodeResult:
    """Run one closed-loop episode of at most `steps` steps (a collision ends it earlier).

    `scenario` is a Scenario or a family name (then generated from map_name, seed and book.params).
    `perception` maps a Frame to 3D boxes, or is "ground_truth". A perception with a `reset()` method
    (a tracker: perception/stack.py) is reset before the first frame. With render=False and
    ground-truth perception nothing is rendered (fast checks over many seeds); a perception callable
    needs frames.
    """
    if steps < 1:
        raise ValueError(f"steps must be >= 1, got {steps}")
    if isinstance(scenario, str):
        scenario = make_scenario(scenario, map_name, seed, book.params)
    gt = perception == "ground_truth" or perception is ground_truth
    if not render and not gt:
        raise ValueError("a perception callable needs rendered frames (render=True)")
    images: list[np.ndarray] = []
    frames: list[Frame] = []
    if not gt and hasattr(perception, "reset"):
        perception.reset()  # type: ignore[union-attr]
    with Episode(book, scenario, camera, fog, max_objects) as episode:
        for _ in range(steps):
            if episode.done:
                break
            boxes = None
            if render:
                frame = episode.observe()
                images.append(frame.rgb)
                if keep_frames:
                    frames.append(frame)
                if not gt:
                    boxes = perception(frame)  # type: ignore[operator]
            episode.step(boxes, score=False)
        records = episode.records
        violations = episode.violations()
        cam = episode.camera
        collision = episode.collision
        used_book = episode.book
    n = cam.resolution
    return EpisodeResult(
        scenario=scenario,
        rule_names=tuple(used_book.rule_names),
        overs=tuple(r.over for r in used_book.rules),
        images=np.stack(images) if images else np.zeros((0, n, n, 3), dtype=np.uint8),
        frames=tuple(frames),
        perceived=tuple(r.perceived for r in records),
        realization=stack_states([r.state for r in records]),
        perceived_realization=stack_states([r.perceived_state for r in records]),
        commands=np.array([r.command for r in records]),
        violations=violations,
        collision=collision,
    )
