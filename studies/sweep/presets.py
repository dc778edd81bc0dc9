"""Built-in sweeps, as TOML text parsed like any spec file (``rled sweep PRESET``)."""

from __future__ import annotations

from ...controllers.reference import DEFAULT_HORIZON

_MOTOR_20 = "\n".join(
    f'rel_{field}_joint{j} = {{ distribution = "uniform", low = -0.2, high = 0.2 }}'
    for field in ("L", "R", "Ke", "KN", "J")
    for j in (1, 2)
)

PRESETS: dict[str, str] = {
    "paper-robustness": f"""
# Section IV under uncertainty: the true load anywhere in 0-60 kg and every true motor parameter
# within +-20 % of the paper's, drawn independently per joint; the controller keeps its nominal
# knowledge (20 kg load, the paper's L0, R0, K_e0).
[base]
horizon = {DEFAULT_HORIZON!r}

[sweep]
mode = "monte_carlo"
samples = 200
seed = 2026
laws = ["full", "simplified", "torque_level"]
metrics = ["rms_error", "max_abs_error", "max_abs_voltage", "max_abs_current_error"]

[dimensions]
load_mass = {{ distribution = "uniform", low = 0.0, high = 60.0 }}
{_MOTOR_20}
""",
    "paper-voltage-limits": f"""
# Section IV with drives limited to 24-400 V per joint (0: no limit, the ideal drive the paper
# assumes; its full law asks for about 2.5 kV in the first milliseconds). The voltage limit is a
# run-time value of the compiled loops: one library per law serves the whole grid.
[base]
horizon = {DEFAULT_HORIZON!r}

[sweep]
mode = "grid"
laws = ["full", "simplified", "torque_level"]

[dimensions]
voltage_limit = [0.0, 24.0, 48.0, 100.0, 200.0, 400.0]
""",
    "exact-vs-simplified": f"""
# Where does the full law's exact dI_d/dt buy more than the simplified law? The paper's reference
# played up to 8 times faster and at half to full amplitude.
[base]
horizon = {DEFAULT_HORIZON!r}

[sweep]
mode = "grid"
laws = ["full", "simplified"]

[dimensions]
frequency_scale = [1.0, 2.0, 4.0, 8.0]
amplitude_scale = [0.5, 1.0]
""",
}


def preset_text(name: str) -> str:
    """The TOML text of a preset (KeyError listing the presets if unknown)."""
    if name not in PRESETS:
        raise KeyError(f"unknown sweep preset {name!r}; presets are {', '.join(PRESETS)}")
    return PRESETS[name]
