"""One exception family for the whole package.

Entry points catch :class:`VslamWeatherError` and print its message as one line with exit code 1
(2 for bad arguments); anything else keeps its traceback because it is a bug, not bad input.
Messages name the offending file, line, parameter or value and, where possible, the fix.
"""

from __future__ import annotations


class VslamWeatherError(Exception):
    """Base of every error this package raises on purpose."""


class CatalogError(VslamWeatherError, ValueError):
    """A sequence id that is not in the catalog or is not a plain name."""


class WeatherError(VslamWeatherError, ValueError):
    """A weather parameter outside its range or unknown."""


class SequenceError(VslamWeatherError):
    """A sequence folder or bag that is missing, malformed or inconsistent."""


class SceneError(VslamWeatherError):
    """A world, vehicle or renderer that cannot be built or used."""


class RecorderError(VslamWeatherError):
    """A recording that cannot be started or written."""


class ExportError(VslamWeatherError):
    """A conversion that cannot be done (target exists, unsupported format...)."""


class EvaluationError(VslamWeatherError):
    """Trajectories that cannot be compared (no overlap, unreadable estimate...)."""


class ParameterError(VslamWeatherError, ValueError):
    """A node or CLI parameter with an invalid value."""
