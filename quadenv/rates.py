"""The envs' rates and time limit, in one place (no PyBullet import, so configs can read
them): the control (= physics) rate, the policy rate a default step comes nearest, and the
simulated time after which an episode is truncated."""

from __future__ import annotations

# One physics step per control tick. 500 Hz (legged_gym steps at 200 Hz, PyBullet's default
# is 240 Hz) halves the cost of a simulated second against 1 kHz, the paper's drivers' rate,
# which is one argument away (``control_hz=1000``) with its own shipped calibration.
CONTROL_RATE_HZ = 500.0
LEGACY_CONTROL_HZ = 1000.0  # the default before issue 31: runs saved then ran at it
NOMINAL_POLICY_HZ = 40.0  # the policy rate the default (``policy_hz=None``) comes nearest
EPISODE_SECONDS = 20.0  # simulated time after which an episode is truncated


def default_ticks_per_step(control_hz: float, multiple: int = 1,
                           policy_hz: float = NOMINAL_POLICY_HZ) -> int:
    """Control ticks per policy step nearest ``control_hz / policy_hz``: a multiple of
    ``multiple``, at least 10; ties go to fewer ticks. 25 at 1 kHz (40 Hz), 12 at 500 Hz
    (41.7 Hz: a 24 ms step)."""
    target = control_hz / policy_hz
    first = -(-10 // multiple) * multiple
    low = max(first, int(target // multiple) * multiple)
    return min((low, low + multiple), key=lambda ticks: (abs(ticks - target), ticks))


def step_rates(control_hz: float, policy_hz: float = NOMINAL_POLICY_HZ) -> dict[str, float]:
    """``control_hz`` and the policy rate nearest ``policy_hz`` that splits it into a whole
    number (>= 10) of ticks, as env keyword arguments: 40 Hz at 1 kHz, 500/12 Hz at 500 Hz."""
    return {"control_hz": control_hz,
            "policy_hz": control_hz / default_ticks_per_step(control_hz, 1, policy_hz)}


def episode_steps(step_seconds: float) -> int:
    """Policy steps of ``step_seconds`` in ``EPISODE_SECONDS``, rounded up: 800 at 25 ms,
    834 at 24 ms."""
    return int(-(-(EPISODE_SECONDS - 1e-9) // step_seconds))
