"""The errors smamuscle raises on purpose; the CLI gives each its exit code and message.

- :class:`ConfigError` (exit 2): input the tool refuses, a parameter, a file, a setting;
  it names the problem and the fix. ``ParameterError``, ``ScenarioScriptError`` and
  ``CampaignError`` are ConfigErrors.
- :class:`CalibrationError` (exit 1): a rig whose calibration identifies no usable model.
- :class:`PhysicsError` (exit 1): a run the physics could not carry, a divergence, a
  MuJoCo failure or warning, a non-finite output; it names the time, run and unit.
"""
from __future__ import annotations


class ConfigError(ValueError):
    """Input the tool refuses (CLI exit 2); the message names the problem and the fix."""


class CalibrationError(RuntimeError):
    """A calibration that identifies no usable model (the wires do not transform, or the
    output hardly changes, or it does not settle); the CLI exits 1 with its message."""


class PhysicsError(RuntimeError):
    """A run the physics could not carry on (divergence, MuJoCo failure, non-finite output);
    the CLI exits 1 with its message."""
