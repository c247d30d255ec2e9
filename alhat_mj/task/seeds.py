"""The named seed ranges of the project's episodes: which seeds test, which validate, which
fly the demonstrations.

Episode ``i`` of an evaluation from seed ``S`` is ``env.reset(seed=S + i)``, so a range of
seeds is a fixed set of hazard fields and initial states.  The ranges are disjoint: nothing is
tuned or chosen on the test seeds, and demonstrations never fly a validation or test episode
(``alhat_mj.learning.config`` checks it).  The further validation ranges used to choose between
models are listed in ``training/EXPERIMENTS.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["SeedRange", "TEST", "VALIDATION", "DEMONSTRATIONS", "COMPARISON"]


@dataclass(frozen=True)
class SeedRange:
    """``count`` consecutive episode seeds from ``start``, named for error messages."""

    name: str
    start: int
    count: int

    @property
    def stop(self) -> int:
        """One past the last seed."""
        return self.start + self.count

    def overlaps(self, start: int, count: int) -> bool:
        """Whether seeds ``start`` ... ``start + count - 1`` share a seed with this range."""
        return count > 0 and start < self.stop and self.start < start + count

    def __str__(self) -> str:
        return f"{self.name} seeds {self.start}-{self.stop - 1}"


#: the test episodes of every published table (``alhat results``, ``alhat demo``)
TEST = SeedRange("test", 1000, 200)
#: validation during training (``TrainConfig.eval_seed``, ``eval_episodes``)
VALIDATION = SeedRange("validation", 5000, 50)
#: demonstration episodes (``TrainConfig.demo_seed``, ``demo_episodes``)
DEMONSTRATIONS = SeedRange("demonstration", 100_000, 200)
#: the test episodes of ``alhat sweep`` (recipe comparisons): a choice between recipes is not
#: made on the published test seeds
COMPARISON = SeedRange("comparison", 10_000, 1000)
