"""The bench's result: every item's rows and the machine they ran on (bench.json's content)."""

from __future__ import annotations

import importlib.metadata as md
import os
import platform
from dataclasses import dataclass
from pathlib import Path

from ..coordination import Row as CoordinationRow
from .config import BenchConfig
from .item1_peers import PeerCase
from .item2_scaling import Scaling
from .item3_backends import BackendRow
from .item4_distributed import DistributedRow
from .item5_profile import Profile
from .item6_variants import HessianRow, VariantRow
from .item7_interior_point import InteriorPoint
from .item8_cold_start import ColdStart
from .item9_acados import AcadosItem

#: the packages whose versions the header gives
PACKAGES = ("numpy", "scipy", "numba", "osqp", "qpsolvers", "casadi")


@dataclass(frozen=True)
class Machine:
    """What the bench ran on."""

    cpu: str
    cores: int
    python: str
    versions: dict[str, str | None]  #: None: not installed


@dataclass(frozen=True)
class BenchReport:
    """Every item's rows: bench.json, and what bench.md and the plots are made from."""

    machine: Machine
    config: BenchConfig
    peers: list[PeerCase]
    scaling: Scaling
    backends: list[BackendRow]
    distributed: list[DistributedRow]
    profile: list[Profile]
    variants: list[VariantRow]
    mdmpc_hessians: list[HessianRow]
    interior_point: InteriorPoint
    cold_start: list[ColdStart]
    acados: AcadosItem
    coordination: list[CoordinationRow]


def machine() -> Machine:
    """CPU, cores and package versions."""
    cpu = platform.processor()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    versions: dict[str, str | None] = {}
    for package in PACKAGES:
        try:
            versions[package] = md.version(package)
        except md.PackageNotFoundError:
            versions[package] = None
    return Machine(cpu, os.cpu_count() or 1, platform.python_version(), versions)
