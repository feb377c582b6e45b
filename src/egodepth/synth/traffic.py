"""The street's traffic: the Traffic options and the vehicles that move along the road.

`Traffic` (and its `TRAFFIC_PRESETS`) says what moves and stands on the street;
`default_traffic` draws the moving cars every world has (oncoming cars, cars ahead in the
ego lane), `_oncoming_scaled` and `_with_lead_car` apply the non-default options, and
`_parked_probability` turns a parked-car density multiplier into a slot probability. The
static street (parked cars included) is built in world.py, which imports this module.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from egodepth.synth.world import Road

# lane centres: the ego lane at d = -LANE_OFFSET, the oncoming lane at +LANE_OFFSET
LANE_OFFSET = 1.75
# Parked cars: a slot along the parking strip holds a car with this probability; a car
# advances the slot by its length plus a gap (about 5.95 m on average), an empty slot by
# 5-25 m (15 m), so the density is PARKED_P / (5.95 PARKED_P + 15 (1 - PARKED_P)) per metre.
PARKED_P = 0.45
_PARKED_ADVANCE, _EMPTY_ADVANCE = 5.95, 15.0
_CAR_COLORS = np.array([
    [0.8, 0.8, 0.82], [0.1, 0.1, 0.12], [0.6, 0.05, 0.05], [0.1, 0.2, 0.5],
    [0.5, 0.5, 0.52], [0.9, 0.9, 0.9], [0.2, 0.35, 0.2], [0.7, 0.6, 0.2],
])


@dataclass(frozen=True)
class Traffic:
    """What moves and stands on the street, beyond the street itself.

    The defaults are the traffic every world had before the options existed, drawn from the
    drive's own generator; a non-default option draws its randomness from a separate
    generator (generate.py: `[seed, drive, 7]`), so a default world is unchanged byte for
    byte and an option changes only what it names.
    """

    # probability that a drive has a lead car: ahead in the ego lane for the whole drive, a
    # Newell car-follower (the ego car is where the lead car was a reaction time earlier,
    # 0.8-1.2 s, minus a standstill gap of 7.5-9.5 m; gap capped at 18-22 m), so it keeps
    # pace, stops where the ego car stops and starts with it: on a KITTI trajectory it is
    # the car that moves with the camera and that DispNet can paint as a hole
    lead_car: float = 0.0
    # multiplier of the parked-car density (1 = PARKED_P; at most about 4x, every slot full)
    parked: float = 1.0
    # multiplier of the number of oncoming cars (below 1 each is kept with that probability)
    oncoming: float = 1.0
    # write egodepth_gt/pace_0C masks (the pixels of vehicles moving with the camera); only
    # asked for, so that a default world's folder is what it always was
    pace_mask: bool = False

    def __post_init__(self):
        if not 0.0 <= self.lead_car <= 1.0:
            raise ValueError(f"lead_car: expected a probability in [0, 1], got {self.lead_car}")
        for name in ("parked", "oncoming"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: expected a multiplier >= 0, got {v}")

    @property
    def is_default(self) -> bool:
        return self == Traffic()


# `synth --traffic NAME`. kitti-city: KITTI's city and residential drives (Karlsruhe) have
# a car ahead in about half of them and streets lined with parked cars on both sides;
# light: a quieter street. Both write the pace masks eval-depth's `pace` split reads.
TRAFFIC_PRESETS = {
    "default": Traffic(),
    "kitti-city": Traffic(lead_car=0.5, parked=2.0, oncoming=1.0, pace_mask=True),
    "light": Traffic(lead_car=0.25, parked=0.5, oncoming=0.5, pace_mask=True),
}


@dataclass
class Vehicle:
    """A moving vehicle: arc length per frame s [F], lateral offset d, heading flip."""

    s: np.ndarray
    d: float
    oncoming: bool
    length: float
    width: float
    height: float
    color: np.ndarray
    seed: float


def default_traffic(road: Road, T_world_from_imu: np.ndarray, rng: np.random.Generator):
    """Oncoming cars (6-15 m/s) in the left lane, and cars ahead in the ego lane that keep
    at least 8 m of gap, so the ego car never drives through one."""
    n = len(T_world_from_imu)
    t = np.arange(n) * 0.1
    s_ego, _ = road.frame_coords(T_world_from_imu[:, :2, 3])
    s_ego = np.maximum.accumulate(s_ego)
    out = []
    span = road.s[-1] - road.s[0]
    for _ in range(max(2, int(span / 45))):
        v = rng.uniform(6.0, 15.0)
        s_start = rng.uniform(road.s[0], road.s[-1] + v * t[-1])
        out.append(Vehicle(s=s_start - v * t, d=LANE_OFFSET + rng.normal(0, 0.1), oncoming=True,
                           length=rng.uniform(3.9, 4.9), width=rng.uniform(1.7, 1.9),
                           height=rng.uniform(1.4, 1.7),
                           color=_CAR_COLORS[rng.integers(len(_CAR_COLORS))],
                           seed=float(rng.uniform(0, 1000))))
    for k in range(int(rng.integers(1, 3))):
        v = rng.uniform(7.0, 15.0)
        gap = rng.uniform(10, 30) + 25 * k
        s_free = s_ego[0] + gap + v * t
        out.append(Vehicle(s=np.maximum(s_free, s_ego + 8.0 + 4 * k), d=-LANE_OFFSET,
                           oncoming=False, length=rng.uniform(3.9, 4.9),
                           width=rng.uniform(1.7, 1.9), height=rng.uniform(1.4, 1.7),
                           color=_CAR_COLORS[rng.integers(len(_CAR_COLORS))],
                           seed=float(rng.uniform(0, 1000))))
    return out


def _parked_probability(multiplier: float) -> float:
    """The slot probability whose parked-car density is `multiplier` times PARKED_P's
    (capped at 1: every slot taken, about 4x)."""
    rho = multiplier * PARKED_P / (_PARKED_ADVANCE * PARKED_P + _EMPTY_ADVANCE * (1 - PARKED_P))
    return float(min(1.0, _EMPTY_ADVANCE * rho / (1 + (_EMPTY_ADVANCE - _PARKED_ADVANCE) * rho)))


def _random_car(rng: np.random.Generator) -> dict:
    return dict(length=rng.uniform(3.9, 4.9), width=rng.uniform(1.7, 1.9),
                height=rng.uniform(1.4, 1.7), color=_CAR_COLORS[rng.integers(len(_CAR_COLORS))],
                seed=float(rng.uniform(0, 1000)))


def _oncoming_scaled(road: Road, T_world_from_imu: np.ndarray, vehicles: list[Vehicle],
                     multiplier: float, rng: np.random.Generator) -> list[Vehicle]:
    """The default oncoming cars times `multiplier`: below 1 each is kept with that
    probability, above 1 cars drawn like them are added (from rng, not the world's)."""
    oncoming = [v for v in vehicles if v.oncoming]
    ahead = [v for v in vehicles if not v.oncoming]
    keep = rng.random(len(oncoming)) < multiplier
    out = [v for v, k in zip(oncoming, keep, strict=True) if k] if multiplier < 1 else oncoming
    t = np.arange(len(T_world_from_imu)) * 0.1
    for _ in range(int(round(max(0.0, multiplier - 1) * len(oncoming)))):
        v = rng.uniform(6.0, 15.0)
        s_start = rng.uniform(road.s[0], road.s[-1] + v * t[-1])
        out.append(Vehicle(s=s_start - v * t, d=LANE_OFFSET + rng.normal(0, 0.1), oncoming=True,
                           **_random_car(rng)))
    return out + ahead


def ego_arc_length(road: Road, xy: np.ndarray) -> np.ndarray:
    """Arc length [F] along the road of the ego positions xy [F,2], non-decreasing.

    The nearest centreline sample is searched within 25 m of the distance driven (the
    centreline was built from this track), not over the whole road, which a real trajectory
    may pass again (a loop, an intersection crossed twice)."""
    xy = np.asarray(xy, dtype=np.float64)
    seg = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    driven = np.concatenate([[0.0], np.cumsum(seg)])
    out = np.empty(len(xy))
    for f, (p, s) in enumerate(zip(xy, driven, strict=True)):
        lo = int(np.searchsorted(road.s, s - 25.0))
        hi = max(int(np.searchsorted(road.s, s + 25.0)), lo + 1)
        j = lo + int(np.argmin(np.linalg.norm(road.xy[lo:hi] - p, axis=1)))
        out[f] = road.s[j] + float((p - road.xy[j]) @ road.tangent[j])
    return np.maximum.accumulate(out)


def _with_lead_car(road: Road, T_world_from_imu: np.ndarray, vehicles: list[Vehicle],
                   probability: float, rng: np.random.Generator) -> list[Vehicle]:
    """vehicles plus, with `probability`, a lead car (Traffic.lead_car); the cars ahead in
    the ego lane are then pushed ahead of it. Every draw is made whether or not the drive
    gets one, so raising the probability keeps the lead cars a lower one gave."""
    u = rng.random()
    s_stand, tau, gap_max = rng.uniform(7.5, 9.5), rng.uniform(0.8, 1.2), rng.uniform(18, 22)
    car = _random_car(rng)
    if u >= probability:
        return vehicles
    n = len(T_world_from_imu)
    t = np.arange(n) * 0.1
    s_ego = ego_arc_length(road, T_world_from_imu[:, :2, 3])
    # Newell's car-following: the lead car is where the ego car will be tau later (the ego
    # car's speed after the drive's end is its last second's), plus the standstill gap
    v_end = (s_ego[-1] - s_ego[max(0, n - 11)]) / max(t[-1] - t[max(0, n - 11)], 0.1)
    t_ahead = t + tau
    s_ahead = np.where(t_ahead <= t[-1], np.interp(t_ahead, t, s_ego),
                       s_ego[-1] + v_end * (t_ahead - t[-1]))
    gap = np.minimum(s_ahead - s_ego + s_stand, gap_max)
    s_lead = np.maximum.accumulate(s_ego + gap)
    out = []
    k = 0
    for v in vehicles:
        if not v.oncoming:  # queue the default cars ahead in the ego lane behind nobody
            v = Vehicle(s=np.maximum(v.s, s_lead + 10.0 + 6.0 * k), d=v.d, oncoming=False,
                        length=v.length, width=v.width, height=v.height, color=v.color,
                        seed=v.seed)
            k += 1
        out.append(v)
    out.append(Vehicle(s=s_lead, d=-LANE_OFFSET, oncoming=False, **car))
    return out
