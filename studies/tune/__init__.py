"""Gain tuning: CMA-ES per law on a sweep's uncertainty samples and cluster, then a held-out comparison."""

from .tuning import TuneOutcome, run_tune
from .tuning_presets import PRESETS
from .tuning_spec import TuneSpec, load_tune_spec, parse_tune_toml

__all__ = ["PRESETS", "TuneOutcome", "TuneSpec", "load_tune_spec", "parse_tune_toml", "run_tune"]
