"""Studies composed from the engine and the Falcon model: runs, paper, bench, sweeps."""
