"""What one ``sqpmpc bench`` measures: the settings every item reads, passed in as one object."""

from __future__ import annotations

from dataclasses import dataclass

from sqpmpc.clock import CLOCKS
from sqpmpc.controllers.distributed import CONTRACTIONS
from sqpmpc.errors import unknown_name

from ..runs import CoordinationSettings, check_coordination


@dataclass(frozen=True)
class Size:
    """How much of an item runs: closed-loop steps and horizons."""

    steps: int  #: closed-loop steps of each run
    horizons: tuple[int, ...]  #: the horizons N it runs


@dataclass(frozen=True)
class BenchConfig(CoordinationSettings):
    """The settings of one bench run; the defaults are ``sqpmpc bench``'s.

    The coordination and network apply to every item's distributed controllers; the
    coordination item compares its own schemes and pass counts under this network.
    """

    quick: bool = False  #: the CI version: fewer steps and horizons in every item
    rti: bool = False  #: item 2 also runs NMPC in the real-time iteration
    contraction: str = "sampled"  #: mDMPC's and rDMPC's contraction form in every item
    clock: str = "wall"  #: rDMPC's clock in every item: wall (real time) or cost

    DERIVED = ("repeatable",)

    def __post_init__(self) -> None:
        check_coordination(self)
        if self.contraction not in CONTRACTIONS:
            raise unknown_name("contraction form", self.contraction, CONTRACTIONS)
        if self.clock not in CLOCKS:
            raise unknown_name("clock", self.clock, CLOCKS)

    def size(self, quick: Size, full: Size) -> Size:
        """An item's ``quick`` size under ``--quick``, else its ``full`` one."""
        return quick if self.quick else full

    @property
    def repeatable(self) -> bool:
        """Whether the columns but the timings repeat: not with rDMPC on the wall clock."""
        return self.clock != "wall"
