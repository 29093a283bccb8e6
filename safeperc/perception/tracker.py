"""A multi-object tracker: constant-velocity Kalman filters in the ego's odometry frame, vectorized over tracks.

Data flow: perception/fusion.py's `Measurements` of one frame + the frame's odometry (the distance the
ego's front bumper has travelled) -> `Tracker.update` -> the confirmed tracks as `TrackView`s ->
perception/stack.py turns them into `Box3D`s for the controller.

Model. Each track's state is (X, Y, VX, VY): X = odometry + gap, so X is the object's position along
the lane in a frame fixed to the road (the ego's own motion is removed exactly by its odometry, the
"gating on ego odometry"), Y its lateral offset (the ego keeps its lane centre), VX, VY its velocities.
Prediction is constant velocity over dt with white-noise acceleration (sigma_ax along the lane: a
lead braking at 8 m/s^2 stays inside the gate; sigma_ay sideways). A measurement is (X, Y, VX); where
the radar gave no speed, the VX row of H is zero (with unit R), which removes it from the update
exactly.

Association. Mahalanobis distance of each measurement to each predicted track on (X, Y); pairs
beyond the chi-square gate (`gate`, 2 degrees of freedom) are never matched, nor pairs whose radar
speed lies more than `speed_gate` standard deviations from the track's; the rest greedily,
closest first (global nearest neighbour; no scipy here for an optimal assignment, and with objects
metres apart the greedy and the optimal assignment agree).

Track life. A measurement that matches nothing opens a tentative track (VX from the radar, or 0 with
sigma `init_speed_sigma`: an unknown object is taken to be standing, the cautious prior for c_i). A
tentative track is confirmed after `confirm_hits` hits within its last `confirm_window` frames, and
deleted when it can no longer reach that. A confirmed track coasts (predicted, still reported)
through up to `max_coast` consecutive misses, then is deleted; so is any track whose object is behind
the ego's rear or whose position sigma exceeds `max_sigma`. A confirmed track that no box measured
may be measured by a radar return that no box took (`RadarReturns`: gap and speed, gated like the
rest, the return near the point of the track's footprint nearest the radar; a return off the centre
line also measures the lateral offset, from the footprint's inner edge): the radar keeps a track
through the camera's misses in fog, but never opens one. The reported speed is the estimate shrunk
towards 0 by `speed_confidence` standard deviations (never across 0): the controller's c_i and v_max
grow with a smaller |v_i|, so an uncertain speed errs on the cautious side.

Deterministic: no randomness; the output order is the track id order (creation order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from safeperc.perception.fusion import Measurements, RadarReturns
from safeperc.world.actors import class_type

_X, _Y, _VX, _VY = range(4)
_POPCOUNT = np.array([bin(i).count("1") for i in range(1 << 10)], dtype=np.int64)  # hits in a history word


@dataclass(frozen=True)
class TrackerSpec:
    """Filter noise and track-management thresholds (module docstring)."""

    dt: float = 0.1  # s between frames (the rule file's dt)
    sigma_ax: float = 6.0  # m/s^2, process noise along the lane
    sigma_ay: float = 1.5  # m/s^2, sideways
    init_speed_sigma: float = 8.0  # m/s, of a track opened without a radar speed
    gate: float = 13.8  # chi-square, 2 dof, 99.9 %
    speed_gate: float = 4.0  # standard deviations a radar speed may lie from the track's speed
    confirm_hits: int = 2
    confirm_window: int = 3
    max_coast: int = 8  # frames a confirmed track survives without a measurement
    max_sigma: float = 4.0  # m of position sigma beyond which a coasting track is dropped
    behind: float = 4.5  # m: a track whose gap is below -behind has been passed (the ego's length)
    speed_confidence: float = 2.0  # standard deviations the reported speed is shrunk towards 0
    radar_updates: bool = True  # returns no box took may update a confirmed track the camera missed
    radar_gate: float = 10.8  # chi-square, 1 dof (gap), 99.9 %
    radar_lateral: float = 1.0  # m (+ 2 lateral sigmas, at most twice it) from the footprint's nearest point
    radar_width_sigma: float = 0.3  # m, of the centre placed half a nominal width beyond a return's point
    n_classes: int = 5

    def __post_init__(self) -> None:
        if not 1 <= self.confirm_hits <= self.confirm_window <= 10:
            raise ValueError(f"need 1 <= confirm_hits <= confirm_window <= 10, got {self.confirm_hits}, "
                             f"{self.confirm_window}")
        if self.dt <= 0 or self.max_coast < 0:
            raise ValueError("need dt > 0 and max_coast >= 0")


@dataclass(frozen=True)
class TrackView:
    """One confirmed track as the controller reads it (ego frame of the current frame)."""

    track_id: int
    gap: float  # m
    lateral: float  # m
    speed: float  # m/s along the lane, shrunk towards 0 (module docstring)
    speed_estimate: float  # m/s, the filter's mean
    cls: int
    score: float  # mean detector score of its hits
    misses: int  # consecutive frames without a measurement (0: measured now)


class Tracker:
    """The tracks of one episode; `reset()` between episodes."""

    def __init__(self, spec: TrackerSpec = TrackerSpec()) -> None:
        self.spec = spec
        dt = spec.dt
        self._F = np.eye(4)
        self._F[_X, _VX] = self._F[_Y, _VY] = dt
        q = np.zeros((4, 4))
        for pos, vel, s in ((_X, _VX, spec.sigma_ax), (_Y, _VY, spec.sigma_ay)):
            q[pos, pos], q[pos, vel], q[vel, vel] = dt**4 / 4 * s**2, dt**3 / 2 * s**2, dt**2 * s**2
            q[vel, pos] = q[pos, vel]
        self._Q = q
        self.reset()

    def reset(self) -> None:
        self.x = np.zeros((0, 4))  # (T, 4) state
        self.P = np.zeros((0, 4, 4))  # (T, 4, 4) covariance
        self.ids = np.zeros(0, dtype=np.int64)
        self.history = np.zeros(0, dtype=np.int64)  # bit i: a hit i frames ago
        self.misses = np.zeros(0, dtype=np.int64)
        self.confirmed = np.zeros(0, dtype=bool)
        self.votes = np.zeros((0, self.spec.n_classes))  # score-weighted class votes
        self.score_sum = np.zeros(0)
        self.hits = np.zeros(0, dtype=np.int64)
        self._next_id = 0
        self._started = False
        self.last_track_ids = np.zeros(0, dtype=np.int64)  # per measurement of the last update: its track's id

    def __len__(self) -> int:
        return len(self.ids)

    # ------------------------------------------------------------------ filter
    def _predict(self) -> None:
        self.x = self.x @ self._F.T
        self.P = self._F @ self.P @ self._F.T + self._Q

    def _gate_costs(self, z: np.ndarray, r: np.ndarray, has_speed: np.ndarray) -> np.ndarray:
        """(T, K) squared Mahalanobis distance on (X, Y); inf outside the gate, or where a radar speed
        is more than `speed_gate` standard deviations from the track's speed."""
        if len(self.ids) == 0 or len(z) == 0:
            return np.full((len(self.ids), len(z)), np.inf)
        innov = z[None, :, :2] - self.x[:, None, :2]  # (T, K, 2)
        S = self.P[:, None, :2, :2] + r[None, :, :2, :2]  # (T, K, 2, 2)
        a, b, c, d = S[..., 0, 0], S[..., 0, 1], S[..., 1, 0], S[..., 1, 1]
        det = a * d - b * c
        i0, i1 = innov[..., 0], innov[..., 1]
        d2 = (d * i0 * i0 - (b + c) * i0 * i1 + a * i1 * i1) / det
        speed_ok = self._speed_ok(np.arange(len(self.ids)), z[:, 2], r[:, 2, 2], has_speed)
        return np.where((d2 <= self.spec.gate) & speed_ok, d2, np.inf)

    def _speed_ok(self, tracks: np.ndarray, speed: np.ndarray, var: np.ndarray, has_speed: np.ndarray) -> np.ndarray:
        """(len(tracks), K): True where a measurement has no radar speed, or its speed lies within
        `speed_gate` standard deviations (track's and measurement's) of the track's."""
        dv = np.abs(speed[None, :] - self.x[tracks, None, _VX])
        sv = np.sqrt(self.P[tracks, None, _VX, _VX] + var[None, :])
        return ~has_speed[None, :] | (dv <= self.spec.speed_gate * sv)

    def _update(self, t: np.ndarray, z: np.ndarray, H: np.ndarray, R: np.ndarray) -> None:
        """Kalman update of tracks t (A,) with measurements z (A, 3), H (A, 3, 4), R (A, 3, 3) (Joseph form)."""
        x, P = self.x[t], self.P[t]
        S = H @ P @ H.transpose(0, 2, 1) + R
        K = P @ H.transpose(0, 2, 1) @ np.linalg.inv(S)  # (A, 4, 3)
        innov = z - np.einsum("aij,aj->ai", H, x)
        self.x[t] = x + np.einsum("aij,aj->ai", K, innov)
        IKH = np.eye(4)[None] - K @ H
        self.P[t] = IKH @ P @ IKH.transpose(0, 2, 1) + K @ R @ K.transpose(0, 2, 1)

    # ------------------------------------------------------------------ one frame
    def update(self, meas: Measurements, odometry: float) -> list[TrackView]:
        """Predict every track to this frame, associate, update, manage; returns the confirmed tracks."""
        spec = self.spec
        if self._started:
            self._predict()
        self._started = True
        k = len(meas)
        z = np.zeros((k, 3))
        z[:, 0] = odometry + meas.gap
        z[:, 1] = meas.lateral
        has_speed = np.isfinite(meas.speed)
        z[:, 2] = np.where(has_speed, meas.speed, 0.0)
        R = np.zeros((k, 3, 3))
        R[:, 0, 0] = meas.sigma[:, 0] ** 2
        R[:, 1, 1] = meas.sigma[:, 1] ** 2
        R[:, 2, 2] = np.where(has_speed, np.where(np.isfinite(meas.sigma[:, 2]), meas.sigma[:, 2], 1.0) ** 2, 1.0)
        H = np.zeros((k, 3, 4))
        H[:, 0, _X] = H[:, 1, _Y] = 1.0
        H[:, 2, _VX] = has_speed.astype(np.float64)

        cost = self._gate_costs(z, R, has_speed)
        ids_before = self.ids.copy()
        track_of = np.full(k, -1, dtype=np.int64)
        taken = np.zeros(len(self.ids), dtype=bool)
        if cost.size:
            for flat in np.argsort(cost, axis=None, kind="stable"):
                ti, mi = divmod(int(flat), k)
                if not np.isfinite(cost[ti, mi]):
                    break
                if not taken[ti] and track_of[mi] < 0:
                    taken[ti], track_of[mi] = True, ti
        matched = np.flatnonzero(track_of >= 0)
        if len(matched):
            t = track_of[matched]
            self._update(t, z[matched], H[matched], R[matched])
            self.votes[t, meas.cls[matched]] += meas.score[matched]
            self.score_sum[t] += meas.score[matched]
            self.hits[t] += 1
        if spec.radar_updates and meas.unpaired is not None and len(meas.unpaired):
            taken |= self._radar_update(meas.unpaired, odometry, taken)
        self.history = (self.history << 1) & ((1 << spec.confirm_window) - 1)
        self.history[taken] |= 1
        self.misses = np.where(taken, 0, self.misses + 1)
        recent = _POPCOUNT[self.history]
        self.confirmed |= recent >= spec.confirm_hits
        # deletion
        # a tentative track with this many misses in a row cannot reach confirm_hits in its window
        tentative_miss = ~self.confirmed & (self.misses >= spec.confirm_window - spec.confirm_hits + 1)
        lost = self.confirmed & (self.misses > spec.max_coast)
        sigma_pos = np.sqrt(np.maximum(self.P[:, _X, _X], self.P[:, _Y, _Y])) if len(self.ids) else np.zeros(0)
        passed = (self.x[:, _X] - odometry) < -spec.behind if len(self.ids) else np.zeros(0, dtype=bool)
        keep = ~(tentative_miss | lost | (sigma_pos > spec.max_sigma) | passed)
        self._select(keep)
        # births
        new = np.flatnonzero(track_of < 0)
        assigned = np.full(k, -1, dtype=np.int64)
        assigned[matched] = ids_before[track_of[matched]]
        assigned[new] = self._next_id + np.arange(len(new))  # _birth numbers them in this order
        self.last_track_ids = assigned
        if len(new):
            self._birth(z[new], R[new], has_speed[new], meas.cls[new], meas.score[new])
        return self.views(odometry)

    def _radar_update(self, free: RadarReturns, odometry: float, taken: np.ndarray) -> np.ndarray:
        """Update confirmed tracks no box measured from the radar returns no box took.

        A return's point is the nearest point of the object's footprint, not its centre. It may measure
        a track when it lies within `radar_lateral` + 2 lateral sigmas (at most 2 `radar_lateral`: a
        track measured by the radar alone grows in lateral sigma) of the point of the track's footprint,
        at its class's nominal width, nearest the radar; its gap is within `radar_gate` (squared
        Mahalanobis, greedy, closest first) and its speed within the speed gate. It then updates the
        gap, the speed and — when the point lies off the centre line, so that it is the footprint's
        inner edge — the lateral offset (the centre half a nominal width beyond it, sigma of the point
        + `radar_width_sigma`): a track the camera placed in the lane for a car parked beside it is
        moved out by the car's own returns. Returns the tracks updated."""
        spec = self.spec
        updated = np.zeros(len(self.ids), dtype=bool)
        cand = np.flatnonzero(self.confirmed & ~taken)
        if len(cand) == 0:
            return updated
        zx = odometry + free.gap  # (R,)
        has_speed = np.isfinite(free.speed)
        speed = np.where(has_speed, free.speed, 0.0)  # unit variance where none: a zero H row removes it
        var_speed = np.where(has_speed, free.sigma[:, 2], 1.0) ** 2
        d2 = (zx[None, :] - self.x[cand, None, _X]) ** 2 / (self.P[cand, None, _X, _X] + free.sigma[None, :, 0] ** 2)
        half = np.array([class_type(int(c)).width / 2 for c in np.argmax(self.votes[cand], axis=1)])
        y = self.x[cand, _Y]
        nearest = np.clip(0.0, y - half, y + half)  # of the footprint, to the radar on the centre line
        reach = spec.radar_lateral + np.minimum(2.0 * np.sqrt(self.P[cand, _Y, _Y]), spec.radar_lateral)
        beside = np.abs(free.lateral[None, :] - nearest[:, None]) <= reach[:, None]
        speed_ok = self._speed_ok(cand, speed, var_speed, has_speed)
        cost = np.where((d2 <= spec.radar_gate) & beside & speed_ok, d2, np.inf)
        rows, cols = [], []  # candidate index, return index
        used = np.zeros(len(free), dtype=bool)
        for flat in np.argsort(cost, axis=None, kind="stable"):
            ti, ri = divmod(int(flat), len(free))
            if not np.isfinite(cost[ti, ri]):
                break
            if not updated[cand[ti]] and not used[ri]:
                updated[cand[ti]], used[ri] = True, True
                rows.append(ti)
                cols.append(ri)
        if rows:
            c, r = np.array(rows), np.array(cols)
            t, width = cand[c], half[c]
            z = np.zeros((len(t), 3))
            z[:, 0], z[:, 2] = zx[r], speed[r]
            # a return off the centre line is the footprint's inner edge: the centre lies half a width
            # beyond it (as fusion.py does for a box cut by the image side); on the line, no lateral news
            y_ret = free.lateral[r]
            off_line = np.abs(y_ret) > 2.0 * free.sigma[r, 1]
            z[:, 1] = y_ret + np.sign(y_ret) * width
            H = np.zeros((len(t), 3, 4))
            H[:, 0, _X] = 1.0
            H[:, 1, _Y] = off_line.astype(np.float64)
            H[:, 2, _VX] = has_speed[r].astype(np.float64)  # a zero row with unit R: no information
            R = np.zeros((len(t), 3, 3))
            R[:, 0, 0] = free.sigma[r, 0] ** 2
            R[:, 1, 1] = np.where(off_line, (free.sigma[r, 1] + spec.radar_width_sigma) ** 2, 1.0)
            R[:, 2, 2] = var_speed[r]
            self._update(t, z, H, R)
        return updated

    def _select(self, keep: np.ndarray) -> None:
        if keep.all():
            return  # nothing deleted (most frames): no copies
        for name in ("x", "P", "ids", "history", "misses", "confirmed", "votes", "score_sum", "hits"):
            setattr(self, name, getattr(self, name)[keep])

    def _birth(self, z: np.ndarray, R: np.ndarray, has_speed: np.ndarray, cls: np.ndarray, score: np.ndarray) -> None:
        n = len(z)
        x = np.zeros((n, 4))
        x[:, _X], x[:, _Y] = z[:, 0], z[:, 1]
        x[:, _VX] = np.where(has_speed, z[:, 2], 0.0)
        P = np.zeros((n, 4, 4))
        P[:, _X, _X], P[:, _Y, _Y] = R[:, 0, 0], R[:, 1, 1]
        P[:, _VX, _VX] = np.where(has_speed, R[:, 2, 2], self.spec.init_speed_sigma**2)
        P[:, _VY, _VY] = 1.0
        votes = np.zeros((n, self.spec.n_classes))
        votes[np.arange(n), cls] = score
        ids = np.arange(self._next_id, self._next_id + n)
        self._next_id += n
        confirmed = np.full(n, self.spec.confirm_hits <= 1)
        self.x, self.P = np.concatenate([self.x, x]), np.concatenate([self.P, P])
        self.ids = np.concatenate([self.ids, ids])
        self.history = np.concatenate([self.history, np.ones(n, dtype=np.int64)])
        self.misses = np.concatenate([self.misses, np.zeros(n, dtype=np.int64)])
        self.confirmed = np.concatenate([self.confirmed, confirmed])
        self.votes = np.concatenate([self.votes, votes])
        self.score_sum = np.concatenate([self.score_sum, score.astype(np.float64)])
        self.hits = np.concatenate([self.hits, np.ones(n, dtype=np.int64)])

    def views(self, odometry: float) -> list[TrackView]:
        """The confirmed tracks now (coasting ones included)."""
        out = []
        c = self.spec.speed_confidence
        shown = np.flatnonzero(self.confirmed)
        # one conversion to Python numbers per array, not one numpy scalar per field (the loop calls this
        # every step); the arithmetic is the same IEEE operations on the same float64 values
        x, var_v = self.x[shown].tolist(), self.P[shown, _VX, _VX].tolist()
        cls = np.argmax(self.votes[shown], axis=1).tolist()
        mean_score = (self.score_sum[shown] / np.maximum(self.hits[shown], 1)).tolist()
        for j, (track_id, misses) in enumerate(zip(self.ids[shown].tolist(), self.misses[shown].tolist())):
            v = x[j][_VX]
            s = math.sqrt(var_v[j])
            shrunk = max(v - c * s, 0.0) if v >= 0 else min(v + c * s, 0.0)
            out.append(TrackView(track_id, x[j][_X] - odometry, x[j][_Y], shrunk, v, cls[j], mean_score[j], misses))
        return out
