"""Weather parameters in AirSim's vocabulary, validated once.

AirSim's ``simSetWeatherParameter`` takes eight intensities in [0, 1]; the paper's sequences are
points in that space.  Keeping the same names means a user can reproduce an AirSim set-up by
copying numbers.  What each number means physically (visibility, particle density...) lives in
``vslam_weather_ros.sim.weather_model``; this module only holds and checks the numbers.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
import math
from typing import Mapping

from vslam_weather_ros.errors import WeatherError

PARAMETER_NAMES: tuple[str, ...] = (
    'rain', 'road_wetness', 'snow', 'road_snow', 'leaves', 'road_leaves', 'dust', 'fog')


@dataclass(frozen=True)
class WeatherParams:
    """Eight intensities in [0, 1]; all zero is the paper's ``default`` (clear) weather."""

    rain: float = 0.0
    road_wetness: float = 0.0
    snow: float = 0.0
    road_snow: float = 0.0
    leaves: float = 0.0
    road_leaves: float = 0.0
    dust: float = 0.0
    fog: float = 0.0

    def __post_init__(self) -> None:
        for field in fields(self):
            value = getattr(self, field.name)
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise WeatherError(
                    f'weather parameter {field.name}={value!r} must be a number in [0, 1]')
            if not math.isfinite(value) or not 0.0 <= value <= 1.0:
                raise WeatherError(
                    f'weather parameter {field.name}={value!r} is outside [0, 1]')
            object.__setattr__(self, field.name, float(value))

    @property
    def is_clear(self) -> bool:
        return all(getattr(self, name) == 0.0 for name in PARAMETER_NAMES)

    @property
    def has_road_cover(self) -> bool:
        return self.road_wetness > 0 or self.road_snow > 0 or self.road_leaves > 0

    def as_dict(self) -> dict[str, float]:
        return asdict(self)

    def with_values(self, **values: float) -> WeatherParams:
        unknown = sorted(set(values) - set(PARAMETER_NAMES))
        if unknown:
            raise WeatherError(
                f'unknown weather parameter {unknown[0]!r}; valid: {", ".join(PARAMETER_NAMES)}')
        return replace(self, **values)

    def to_string(self) -> str:
        """Compact ``name=value`` list of the non-zero parameters (``clear`` when none)."""
        parts = [f'{name}={getattr(self, name):g}' for name in PARAMETER_NAMES
                 if getattr(self, name) != 0.0]
        return ','.join(parts) if parts else 'clear'

    @classmethod
    def from_mapping(cls, values: Mapping[str, object]) -> WeatherParams:
        unknown = sorted(set(values) - set(PARAMETER_NAMES))
        if unknown:
            raise WeatherError(
                f'unknown weather parameter {unknown[0]!r}; valid: {", ".join(PARAMETER_NAMES)}')
        return cls(**{name: values[name] for name in values})  # type: ignore[arg-type]

    @classmethod
    def parse(cls, text: str) -> WeatherParams:
        """Parse ``rain=0.5,road_wetness=0.25`` (also ``clear`` or empty for all zero)."""
        text = text.strip()
        if text in ('', 'clear', 'default', 'none'):
            return cls()
        values: dict[str, float] = {}
        for item in text.split(','):
            name, sep, raw = item.partition('=')
            name = name.strip()
            if not sep:
                raise WeatherError(
                    f'weather item {item.strip()!r} is not name=value '
                    f'(e.g. rain=0.5,road_wetness=0.25)')
            if name in values:
                raise WeatherError(f'weather parameter {name!r} given twice')
            try:
                values[name] = float(raw)
            except ValueError as err:
                raise WeatherError(
                    f'weather parameter {name}={raw.strip()!r} is not a number') from err
        return cls.from_mapping(values)
