"""A handheld walk through a room: waypoints facing each wall, smooth motion with pauses,
hand jitter, and the tilts that show the floor and ceiling.

Poses are camera-to-world in the OpenCV convention (+z forward, +y down).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .geometry import RoomGeometry, point_in_polygon

EYE_HEIGHT = 1.45
#: How far from the walls the walk keeps, at most and at least (m).
VIEW_DISTANCE = (0.9, 2.2)
REFLEX_CLEARANCE = 0.8


@dataclass
class Walk:
    """Sampled camera motion: time (s), position (N, 3), yaw and pitch (radians)."""

    times: np.ndarray
    positions: np.ndarray
    yaws: np.ndarray
    pitches: np.ndarray

    def pose(self, time: float) -> np.ndarray:
        """The camera-to-world pose at any time, interpolated."""
        position = np.array([np.interp(time, self.times, self.positions[:, k]) for k in range(3)])
        return look_pose(position, float(np.interp(time, self.times, self.yaws)),
                         float(np.interp(time, self.times, self.pitches)))


def look_pose(position: np.ndarray, yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """OpenCV camera-to-world looking along heading `yaw` (from +x, about +Z), tilted by
    `pitch` (positive looks up) and rolled about the view direction."""
    forward = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
    right = np.array([np.sin(yaw), -np.cos(yaw), 0.0])
    down = np.cross(forward, right)
    if roll:
        c, s = np.cos(roll), np.sin(roll)
        right, down = c * right + s * down, -s * right + c * down
    pose = np.eye(4)
    pose[:3, 0], pose[:3, 1], pose[:3, 2], pose[:3, 3] = right, down, forward, position
    return pose


def looking_at(position: np.ndarray, target: np.ndarray, roll: float = 0.0) -> np.ndarray:
    """OpenCV camera-to-world at `position` looking at `target`, image up towards +Z."""
    direction = np.asarray(target, float) - np.asarray(position, float)
    yaw = float(np.arctan2(direction[1], direction[0]))
    pitch = float(np.arctan2(direction[2], np.linalg.norm(direction[:2])))
    return look_pose(np.asarray(position, float), yaw, pitch, roll)


def wall_sweeps(geometry: RoomGeometry) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """For each wall: where a sweep along it starts and ends, and the heading facing it.

    The walker keeps about 45 % of the free depth in front of the wall (within
    VIEW_DISTANCE) and walks from near one end of the wall to near the other.
    """
    sweeps = []
    for a, b in zip(geometry.wall_starts, geometry.wall_ends):
        length = float(np.linalg.norm(b - a))
        along = (b - a) / length
        normal = np.array([along[1], -along[0]])
        centre = (a + b) / 2
        origin = np.array([[*centre, EYE_HEIGHT]]) + np.array([[*normal, 0.0]]) * 0.01
        free, _ = geometry.cast(origin, np.array([[*normal, 0.0]]), boxes=False)
        distance = float(np.clip(0.45 * free[0], *VIEW_DISTANCE))
        inset = min(0.3 * length, max(0.0, length / 2 - distance * 0.5))
        start = a + along * inset + normal * distance
        end = b - along * inset + normal * distance
        sweeps.append((start, end, float(np.arctan2(-normal[1], -normal[0]))))
    return sweeps


def _reflex_vias(outline: np.ndarray) -> np.ndarray:
    """Points just inside each reflex corner of a clockwise outline, to walk around it."""
    vias = []
    for i in range(len(outline)):
        prev, corner, nxt = outline[i - 1], outline[i], outline[(i + 1) % len(outline)]
        turn = np.cross(corner - prev, nxt - corner)
        if turn > 0:  # a left turn on a clockwise loop: the corner points into the room
            d1 = (corner - prev) / np.linalg.norm(corner - prev)
            d2 = (nxt - corner) / np.linalg.norm(nxt - corner)
            inward = d2 - d1
            vias.append(corner - inward / np.linalg.norm(inward) * REFLEX_CLEARANCE)
    return np.array(vias).reshape(-1, 2)


def route(geometry: RoomGeometry, points: np.ndarray) -> list[np.ndarray]:
    """Visit `points` in order, detouring around reflex corners where a leg leaves the room."""
    vias = _reflex_vias(geometry.outline)
    path = [points[0]]
    for start, end in zip(points[:-1], points[1:]):
        samples = start + np.linspace(0, 1, 25)[:, None] * (end - start)
        if len(vias) and not point_in_polygon(samples, geometry.outline).all():
            middle = (start + end) / 2
            path.append(vias[np.argmin(np.linalg.norm(vias - middle, axis=1))])
        path.append(end)
    return path


def handheld_walk(geometry: RoomGeometry, duration: float, rng: np.random.Generator) -> Walk:
    """A densely sampled walk along every wall, facing it, with pauses, jitter, and tilts
    down to the floor and up to the ceiling during each sweep."""
    sweeps = wall_sweeps(geometry)
    points, headings = [], []
    for start, end, heading in sweeps:
        points += [start, end]
        headings += [heading, heading]
    route_points = route(geometry, np.array(points + points[:1]))
    key_positions = np.array(route_points)
    key_headings = _route_headings(route_points, np.array(points), np.unwrap(headings + headings[:1]))
    arc = np.r_[0, np.cumsum(np.linalg.norm(np.diff(key_positions, axis=0), axis=1))]
    samples = 2000
    times = np.linspace(0.0, duration, samples)
    progress = _progress_with_pauses(samples, rng)
    along = progress * arc[-1]
    xy = np.column_stack([np.interp(along, arc, key_positions[:, k]) for k in range(2)])
    yaws = np.interp(along, arc, key_headings)
    phase = progress * 2 * np.pi  # tilts follow the walk, so a pause holds still
    pitches = np.radians(8) * np.sin(3 * phase)
    count = len(sweeps)
    for number in range(count):
        pitches += (-np.radians(52) * _bump(phase, (number + 0.3) / count, 0.4 / count / 3)
                    + np.radians(48) * _bump(phase, (number + 0.65) / count, 0.4 / count / 3))
    jitter = _smooth_noise(rng, samples, 3, 40)
    heights = EYE_HEIGHT + 0.03 * np.sin(phase * 7) + 0.01 * jitter[:, 0]
    positions = np.column_stack([xy + 0.01 * jitter[:, 1:3], heights])
    yaws = yaws + np.radians(1.0) * _smooth_noise(rng, samples, 1, 25)[:, 0]
    pitches = pitches + np.radians(0.8) * _smooth_noise(rng, samples, 1, 25)[:, 0]
    return Walk(times, positions, yaws, pitches)


def _route_headings(route_points: list, points: np.ndarray, headings: np.ndarray) -> np.ndarray:
    """The heading at each route point: a sweep point's own, a detour's in between."""
    result, previous = [], headings[0]
    for index, point in enumerate(route_points):
        matches = np.nonzero(np.all(np.isclose(points, point), axis=1))[0]
        if len(matches):
            previous = headings[matches[0]] if index < len(route_points) - 1 else headings[-1]
            result.append(previous)
        else:
            nxt = next(headings[np.nonzero(np.all(np.isclose(points, p), axis=1))[0][0]]
                       for p in route_points[index + 1:]
                       if np.all(np.isclose(points, p), axis=1).any())
            result.append((previous + nxt) / 2)
    return np.unwrap(np.array(result))


def _bump(phase: np.ndarray, centre: float, width: float = 0.05) -> np.ndarray:
    """A smooth 0..1 bump around `centre` (a fraction of the walk)."""
    return np.exp(-0.5 * ((phase / (2 * np.pi) - centre) / width) ** 2)


PAUSES = 6
#: Each pause holds still for this share of the walk, easing in and out over PAUSE_RAMP.
PAUSE_HOLD = 0.03
PAUSE_RAMP = 0.01


def _progress_with_pauses(samples: int, rng: np.random.Generator) -> np.ndarray:
    """0..1 along the path: a speed that varies and stops dead in several pauses."""
    speed = 1.0 + 0.6 * _smooth_noise(rng, samples, 1, 60)[:, 0]
    time = np.linspace(0, 1, samples)
    for centre in (np.arange(PAUSES) + rng.uniform(0.3, 0.7, PAUSES)) / PAUSES:
        speed *= np.clip((np.abs(time - centre) - PAUSE_HOLD / 2) / PAUSE_RAMP, 0.0, 1.0)
    progress = np.cumsum(np.clip(speed, 0.0, None))
    return (progress - progress[0]) / (progress[-1] - progress[0])


def _smooth_noise(rng: np.random.Generator, samples: int, channels: int,
                  correlation: int) -> np.ndarray:
    """Gaussian noise low-passed over about `correlation` samples, unit standard deviation."""
    raw = rng.normal(size=(samples + 4 * correlation, channels))
    kernel = np.exp(-0.5 * (np.arange(-2 * correlation, 2 * correlation + 1) / correlation) ** 2)
    smooth = np.column_stack([np.convolve(raw[:, k], kernel, mode="valid")[:samples]
                              for k in range(channels)])
    return smooth / smooth.std(axis=0, keepdims=True)
