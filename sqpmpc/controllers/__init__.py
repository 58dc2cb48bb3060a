"""Receding-horizon controllers on the SQP engine, and the auxiliary backstepping law."""

from .base import (
    OK,
    RELAXED,
    Command,
    Controller,
    SafeCommand,
    StepStats,
    SubproblemStats,
    fallback,
)
from .bsc import BacksteppingController
from .distributed import DMPC, MDMPC, RDMPC
from .nmpc import NMPC, centralized_ocp

CONTROLLERS = ("bsc", "nmpc", "dmpc", "mdmpc", "rdmpc")

__all__ = [
    "OK",
    "RELAXED",
    "Command",
    "Controller",
    "SafeCommand",
    "StepStats",
    "SubproblemStats",
    "fallback",
    "BacksteppingController",
    "NMPC",
    "DMPC",
    "MDMPC",
    "RDMPC",
    "CONTROLLERS",
    "centralized_ocp",
]
