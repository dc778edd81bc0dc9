"""Built-in tunings, as TOML text parsed like any spec file (``rled tune PRESET``)."""

from __future__ import annotations

from ...controllers.reference import DEFAULT_HORIZON

_MOTOR_20 = "\n".join(
    f'rel_{field}_joint{j} = {{ distribution = "uniform", low = -0.2, high = 0.2 }}'
    for field in ("L", "R", "Ke", "KN", "J")
    for j in (1, 2)
)

_GAINS = """
[gains]
kappa = { low = 1.0, high = 100.0, scale = "log" }
gamma = { low = 1.0, high = 30.0, scale = "log" }
Gamma = { low = 1.0, high = 300.0, scale = "log" }
sigma = { low = 0.01, high = 10.0, scale = "log" }
"""


def _fair(volts: float, amps: float, saturated: float, seed: int) -> str:
    return f"""
# A fair comparison under a {volts:g} V drive: the full, simplified and torque-level laws each tuned
# (kappa, gamma, Gamma, sigma) for the same drive, the same budget and the same uncertainty -- the
# true load anywhere in 0-60 kg and every true motor parameter within +-20 % per joint, as the
# paper-robustness sweep -- then compared on fresh samples, with the paper's gains as a reference.
# The peak motor current is a hard limit ({amps:g} A); the time the drive clamps the command above
# {100 * saturated:g} % is a penalty (1 deg per 100 % excess).
[base]
horizon = {DEFAULT_HORIZON!r}
voltage_limit = {volts!r}

[dimensions]
load_mass = {{ distribution = "uniform", low = 0.0, high = 60.0 }}
{_MOTOR_20}

[tune]
laws = ["full", "simplified", "torque_level"]
budget = 200
samples = 16
seed = {seed}
holdout_samples = 100

[objective]
metric = "rms_error"
window = "last"
statistic = "cvar"
alpha = 0.25

[constraints]
max_abs_current = {{ max = {amps!r}, mode = "constraint" }}
saturated_fraction = {{ max = {saturated!r}, mode = "penalty", weight = 1.0 }}
{_GAINS}"""


PRESETS: dict[str, str] = {
    "fair-comparison-100V": _fair(100.0, 150.0, 0.1, 2026),
    "fair-comparison-48V": _fair(48.0, 100.0, 0.3, 2048),
    "ur5-boundary-layer": """
# The UR5 with the boundary-layer laws (Remark 4): kappa, Gamma, sigma and the layer's width
# epsilon tuned for a 48 V drive, every true motor parameter within +-20 % (all joints alike), on
# the adaptive scheme (smooth laws); about 10 s per sample on this machine, so a small budget.
[base]
robot = "ur5"
horizon = 1.0
epsilon = 0.05
voltage_limit = 48.0
scheme = "adaptive"

[dimensions]
rel_L = { distribution = "uniform", low = -0.2, high = 0.2 }
rel_R = { distribution = "uniform", low = -0.2, high = 0.2 }
rel_Ke = { distribution = "uniform", low = -0.2, high = 0.2 }
rel_KN = { distribution = "uniform", low = -0.2, high = 0.2 }
rel_J = { distribution = "uniform", low = -0.2, high = 0.2 }

[tune]
laws = ["full", "torque_level"]
budget = 40
samples = 4
seed = 5
holdout_samples = 16

[objective]
metric = "max_abs_error"
window = "last"
statistic = "worst"

[constraints]
max_abs_voltage = { max = 200.0, mode = "penalty", weight = 0.5 }

[gains]
kappa = { low = 1.0, high = 50.0, scale = "log" }
Gamma = { low = 1.0, high = 200.0, scale = "log" }
sigma = { low = 0.01, high = 5.0, scale = "log" }
epsilon = { low = 0.005, high = 1.0, scale = "log" }
""",
}
