"""Smooth hand-held-like camera paths through the room (numpy, float64).

A path is a Lissajous curve in the horizontal plane with a slow height oscillation; the camera yaws
along it (a steady turn plus a wobble) with small pitch and roll wobbles. The training route faces one
side of the room and sweeps its yaw about that direction, as a 7-Scenes sequence mostly looks one way.
The test and unlabeled sequences re-walk that route (:class:`Revisit`): they keep near it, as a second
visit of a mapped room does, but never repeat a training pose. Poses are camera-to-world with OpenCV
axes (x right, y down, z forward) in the world frame of :mod:`dfnet.data.synthetic.layout` (z up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PathSpec:
    freq: tuple[int, int]
    """Lissajous frequencies (cycles per sequence) in x and y."""
    amp: tuple[float, float]
    """Lissajous amplitudes in x and y, metres."""
    center: tuple[float, float] = (0.0, 0.0)
    """Centre of the curve (x, y), metres."""
    height: tuple[float, float, int] = (1.45, 0.2, 3)
    """Camera height: mean, amplitude (metres), cycles per sequence."""
    turns: float = 3.0
    """Full yaw turns over the sequence (sign gives the direction)."""
    yaw_wobble_deg: float = 20.0
    """Amplitude of the yaw wobble on top of the steady turn, degrees."""
    pitch_deg: tuple[float, float] = (-12.0, 10.0)
    """Pitch mean and amplitude, degrees (negative looks down)."""
    roll_deg: float = 4.0
    """Roll amplitude, degrees."""


def look_rotation(yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray) -> np.ndarray:
    """World-from-camera rotations, OpenCV axes, from angles in radians. Shape: (N,) x3 -> (N, 3, 3).

    Yaw 0 looks along +x, yaw pi/2 along +y; positive pitch looks up; roll turns about the view axis.
    """
    fwd = np.stack([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)], axis=-1)
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(fwd, up)
    right /= np.linalg.norm(right, axis=-1, keepdims=True)
    down = np.cross(fwd, right)
    c, s = np.cos(roll)[:, None], np.sin(roll)[:, None]
    x_cam = c * right + s * down
    y_cam = -s * right + c * down
    return np.stack([x_cam, y_cam, fwd], axis=-1)


def _route_poses(t: np.ndarray, spec: PathSpec, ph: np.ndarray, offsets: np.ndarray | None = None) -> np.ndarray:
    """Poses (len(t), 4, 4) of the path ``spec`` with phases ``ph`` (8,) at route parameters ``t`` (cycles).

    ``offsets`` (len(t), 5): added x, y, z (metres) and yaw, pitch (radians); None adds nothing.
    """
    x = spec.center[0] + spec.amp[0] * np.sin(2 * math.pi * spec.freq[0] * t + ph[0])
    y = spec.center[1] + spec.amp[1] * np.sin(2 * math.pi * spec.freq[1] * t + ph[1])
    z = spec.height[0] + spec.height[1] * np.sin(2 * math.pi * spec.height[2] * t + ph[2])
    wob = math.radians(spec.yaw_wobble_deg)
    yaw = ph[3] + 2 * math.pi * spec.turns * t + wob * np.sin(2 * math.pi * 5 * t + ph[4])
    pitch = math.radians(spec.pitch_deg[0]) + math.radians(spec.pitch_deg[1]) * np.sin(2 * math.pi * 4 * t + ph[5])
    roll = math.radians(spec.roll_deg) * np.sin(2 * math.pi * 3 * t + ph[6])
    if offsets is not None:
        x, y, z = x + offsets[:, 0], y + offsets[:, 1], z + offsets[:, 2]
        yaw, pitch = yaw + offsets[:, 3], pitch + offsets[:, 4]
    pose = np.tile(np.eye(4), (len(t), 1, 1))
    pose[:, :3, :3] = look_rotation(yaw, pitch, roll)
    pose[:, :3, 3] = np.stack([x, y, z], axis=-1)
    return pose


def _phases(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0, 2 * math.pi, size=8)


def camera_path(n: int, spec: PathSpec, rng: np.random.Generator) -> np.ndarray:
    """``n`` camera-to-world poses (n, 4, 4) along a closed smooth path; phases drawn from ``rng``."""
    return _route_poses(np.arange(n, dtype=np.float64) / n, spec, _phases(rng))


@dataclass(frozen=True)
class Revisit:
    """A later walk along a mapped route (as 7-Scenes' test sequences re-walk the room): the route at a
    varying pace, displaced by smooth offsets that change a few times per sequence."""

    offset_m: float
    """Amplitude of the horizontal offsets from the route (per axis), metres."""
    height_m: float
    """Amplitude of the height offset, metres."""
    yaw_deg: float
    """Amplitude of the yaw offset, degrees."""
    pitch_deg: float
    """Amplitude of the pitch offset, degrees."""
    cycles: tuple[int, int] = (5, 9)
    """Range of the offsets' cycles per sequence (each offset is a sum of two sines drawn from it)."""
    pace: float = 0.02
    """Amplitude of the pace wobble, as a fraction of the route."""
    start: float = 0.0
    """Where on the route (fraction) the walk starts."""
    chunks: int = 1
    """Stretches the sequence is shot in, evenly spaced along the route (7-Scenes' test split: four chunks of
    50 frames of one recording); 1: one walk over the whole route."""
    frame_step: float | None = None
    """Route fraction between consecutive frames of a chunk (a video's spacing); None: the chunks share the
    route evenly (``1 / n``)."""

    def times(self, n: int) -> np.ndarray:
        """Sequence times (cycles) of ``n`` frames: ``chunks`` runs of consecutive frames ``frame_step`` apart."""
        step = 1.0 / n if self.frame_step is None else self.frame_step
        parts = np.array_split(np.arange(n), self.chunks)
        return np.concatenate([k / self.chunks + step * np.arange(len(p)) for k, p in enumerate(parts)])


def _walk(visit: Revisit, rng: np.random.Generator):
    """The walk ``visit`` with draws from ``rng``, as two functions of sequence time t (cycles, array):
    route position u(t) and offsets (len(t), 5). The draws do not depend on the number of frames."""
    pace_phase = rng.uniform(0, 2 * math.pi)
    amp = np.array(
        [visit.offset_m, visit.offset_m, visit.height_m, math.radians(visit.yaw_deg), math.radians(visit.pitch_deg)]
    )
    freq = rng.integers(visit.cycles[0], visit.cycles[1] + 1, size=(5, 2))
    phase = rng.uniform(0, 2 * math.pi, size=(5, 2))

    def position(t: np.ndarray) -> np.ndarray:
        return visit.start + t + visit.pace * np.sin(2 * math.pi * 2 * t + pace_phase)

    def offsets(t: np.ndarray) -> np.ndarray:
        waves = np.sin(2 * math.pi * freq[None] * t[:, None, None] + phase[None]).sum(-1) / math.sqrt(2.0)
        return waves * amp

    return position, offsets


def revisit_path(
    n: int, route: PathSpec, route_rng: np.random.Generator, visit: Revisit, rng: np.random.Generator
) -> np.ndarray:
    """``n`` poses (n, 4, 4) walking once more along the route that ``camera_path(., route, route_rng)``
    follows (same phases), per ``visit``; the offsets and pace are drawn from ``rng``."""
    position, offsets = _walk(visit, rng)
    t = visit.times(n)
    return _route_poses(position(t), route, _phases(route_rng), offsets(t))


def follow_path(
    n: int,
    route: PathSpec,
    route_rng: np.random.Generator,
    leader: Revisit,
    leader_rng: np.random.Generator,
    visit: Revisit,
    rng: np.random.Generator,
) -> np.ndarray:
    """``n`` poses (n, 4, 4) walking along the displaced path of the walk ``leader`` (drawn from
    ``leader_rng``, as :func:`revisit_path` draws it) rather than along the route: wherever this walk is on
    the route, it takes the leader's offset there, plus small offsets of its own (``visit``, drawn from
    ``rng``, which also gives its start and pace). So it covers the area the leader covers, at other poses."""
    lead_position, lead_offsets = _walk(leader, leader_rng)
    position, offsets = _walk(visit, rng)
    grid = np.linspace(-0.5, 1.5, 20001)  # the leader's route position is monotone in its time (pace < 1)
    t = visit.times(n)
    u = position(t)
    t_lead = np.interp(np.mod(u - leader.start, 1.0) + leader.start, lead_position(grid), grid)
    return _route_poses(u, route, _phases(route_rng), lead_offsets(t_lead) + offsets(t))


TRAIN_PATH = PathSpec(freq=(2, 3), amp=(1.0, 0.6), turns=0.0, yaw_wobble_deg=35.0)
"""The training sequence: a Lissajous over the middle of the floor, facing one way (drawn from the seed) with
a +-35 deg yaw sweep. Like 7-Scenes redkitchen's training frames, its cameras look mostly one way (the length
of their mean optical axis is about 0.9); the earlier route turned seven times, looked every way (0.21) and
left the PoseNet-style baseline at 4.5x the nearest-camera oracle's test error, against 1.6x on redkitchen
(docs/benchmarks.md, section ``scene-stats``)."""
TEST_VISIT = Revisit(offset_m=0.13, height_m=0.065, yaw_deg=6.0, pitch_deg=3.0, chunks=4, frame_step=0.00114)
"""The test sequence: the training route walked again, up to ~0.18 m and ~8 deg off it, shot as 7-Scenes shoots
its test split: four chunks of consecutive frames, each a short video (about 1.7 cm between frames; redkitchen's
are 0.7 cm apart at 30 fps), so that the paper's protocol (every 5th test frame unlabeled) trains near every
test frame, as it does on the real scenes. The offsets were chosen so that its cameras are as far from the
nearest training camera, in position and in angle, as 7-Scenes redkitchen's test frames are from its training
frames (docs/benchmarks.md, section ``scene-stats``); wider offsets reach other passes of the route, where the
nearest training camera faces another way."""
UNLABELED_VISIT = Revisit(offset_m=0.13, height_m=0.065, yaw_deg=6.0, pitch_deg=3.0, start=0.5)
"""The unlabeled sequence for semi-supervised fine-tuning: a third walk, started half-way along the route."""
UNLABELED_NEAR_TEST = Revisit(offset_m=0.05, height_m=0.03, yaw_deg=3.0, pitch_deg=2.0, start=0.5)
"""The unlabeled sequence of ``make_scene(unlabeled_walk="test")``: a walk along the test walk's displaced
path (:func:`follow_path`), started half-way, a few centimetres and degrees off it."""


def nearest_distances(query_N3: np.ndarray, ref_M3: np.ndarray) -> np.ndarray:
    """Distance from each query point to its nearest reference point. Shape: (N, 3), (M, 3) -> (N,)."""
    d = np.linalg.norm(query_N3[:, None, :] - ref_M3[None, :, :], axis=-1)
    return d.min(axis=1)
