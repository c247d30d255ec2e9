"""Non-learned baseline policies of the landing task, behind one small policy protocol.

The protocol every policy follows, and the helpers the baselines share: ``base``.

Policies (module)
-----------------
* ``StraightPolicy`` ("straight"): no brakes, a straight glide to wherever it lands.
* ``RandomPolicy`` ("random"): uniform random brakes, re-seeded per episode.
* ``VectorFieldPolicy`` ("vector-field"): after the rule-based law of Park & Bang (journal):
  hazards are repulsive sources acting on the desired heading; it reads the true hazard map
  and the vehicle state (a privileged, map-aware reference, not a vision policy).
* ``ImageHeuristicPolicy`` ("image-heuristic"): sees only the frames: turns away from the
  side of the latest frame holding more hazard and circles over clear ground (memoryless).
* ``CircleHeuristicPolicy`` ("circle-heuristic"): sees only the frames, remembers a little:
  flies the image heuristic until the latest frame shows, clear and whole, the disc that a
  full-brake circle started now would sweep, then circles there until touchdown.
* ``DriftHeuristicPolicy`` ("drift-heuristic"): sees only the frames: estimates the wind from
  the ground's motion between its frames and, in a wind, holds into it on symmetric brakes
  (avoiding as the image heuristic does) instead of circling downwind.
* ``MapHeuristicPolicy`` ("map-heuristic"): sees only the frames: keeps a map of the ground
  they have shown, placed by its own dead reckoning registered on its frames
  (``seen_ground.GroundMap``), and turns its straight-glide touchdown point onto ground seen
  clear.
* ``TouchdownHeuristicPolicy`` ("touchdown-heuristic"): sees only the frames: the drift
  heuristic whose hover turns to the heading whose drifting touchdown point the latest frame
  shows clear.
* ``WindAwareVectorFieldPolicy`` ("vector-field-wind"): a diagnostic, not a contender: the
  vector-field law also told the true wind, its glides along the ground track.
* ``SeenMapVectorFieldPolicy`` ("vector-field-seen") and ``SeenGroundVectorFieldPolicy``
  ("vector-field-seen-ground"): diagnostics, not contenders: the vector-field law knowing only
  what the episode's frames have shown, placed with the true pose.

``simple`` holds straight and random, ``vector_field`` the vector-field law and its
diagnostics, ``heuristics`` the image and circle heuristics, ``drift`` the drift heuristic and
its wind estimate, ``seen_ground`` the map of seen ground, ``map_heuristic`` the map heuristic,
``touchdown`` the touchdown heuristic.

``BASELINES`` maps each name to a factory ``f(seed=0)``; ``make_baseline(name, seed)`` builds
one.
"""

from __future__ import annotations

from collections.abc import Callable

from .base import Policy, differential_brakes
from .drift import DriftHeuristicPolicy
from .heuristics import CircleHeuristicPolicy, ImageHeuristicPolicy
from .map_heuristic import MapHeuristicPolicy
from .simple import RandomPolicy, StraightPolicy
from .touchdown import TouchdownHeuristicPolicy
from .vector_field import (
    SeenGroundVectorFieldPolicy,
    SeenMapVectorFieldPolicy,
    VectorFieldPolicy,
    WindAwareVectorFieldPolicy,
)

__all__ = ["Policy", "StraightPolicy", "RandomPolicy", "VectorFieldPolicy",
           "WindAwareVectorFieldPolicy", "SeenMapVectorFieldPolicy",
           "SeenGroundVectorFieldPolicy", "ImageHeuristicPolicy",
           "CircleHeuristicPolicy", "DriftHeuristicPolicy", "MapHeuristicPolicy",
           "TouchdownHeuristicPolicy", "BASELINES",
           "make_baseline", "differential_brakes"]


BASELINES: dict[str, Callable[..., Policy]] = {
    StraightPolicy.name: StraightPolicy,
    RandomPolicy.name: RandomPolicy,
    VectorFieldPolicy.name: VectorFieldPolicy,
    WindAwareVectorFieldPolicy.name: WindAwareVectorFieldPolicy,
    SeenMapVectorFieldPolicy.name: SeenMapVectorFieldPolicy,
    SeenGroundVectorFieldPolicy.name: SeenGroundVectorFieldPolicy,
    ImageHeuristicPolicy.name: ImageHeuristicPolicy,
    CircleHeuristicPolicy.name: CircleHeuristicPolicy,
    DriftHeuristicPolicy.name: DriftHeuristicPolicy,
    MapHeuristicPolicy.name: MapHeuristicPolicy,
    TouchdownHeuristicPolicy.name: TouchdownHeuristicPolicy,
}


def make_baseline(name: str, seed: int = 0) -> Policy:
    """The baseline ``name`` (a key of ``BASELINES``) built with ``seed``."""
    try:
        factory = BASELINES[name]
    except KeyError:
        raise ValueError(f"unknown baseline {name!r}; known: {sorted(BASELINES)}") from None
    return factory(seed=seed)
