"""Parameter sweeps: a TOML spec, a seeded sample plan, evaluation on dask.distributed, tidy outputs."""

from .plan import sample_plan
from .presets import PRESETS
from .runner import SweepOutcome, run_sweep
from .spec import SpecError, SweepSpec, load_spec, parse_toml

__all__ = ["PRESETS", "SpecError", "SweepOutcome", "SweepSpec", "load_spec", "parse_toml", "run_sweep", "sample_plan"]
