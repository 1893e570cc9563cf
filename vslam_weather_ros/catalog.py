"""The 36 sequence ids of the paper and their mapping onto weather parameters.

Ids are ``<world>_<family>[_<level>]``.  For the precipitation families (snow, rain, leaves) the
level is the *road* coverage in percent (urban only; 0 when omitted) and the falling intensity is
the constant :data:`FALLING_INTENSITY`: the paper varies only the road cover within a family and
does not state the falling intensity, so we fix one value and say so.  For fog and dust the level
is the density in percent and is required.  An id is also a folder name under the data root, so
it is checked to be a plain name before anything touches the file system.
"""

from __future__ import annotations

from dataclasses import dataclass
import re

from vslam_weather_ros.errors import CatalogError
from vslam_weather_ros.weather import WeatherParams

WORLDS: tuple[str, ...] = ('urban', 'terrain')
LEVELS: tuple[int, ...] = (25, 50, 75, 100)
#: Falling rain/snow/leaves intensity of the precipitation sequences (AirSim scale 0..1).
FALLING_INTENSITY = 0.5

#: family -> (falling parameter, road parameter or None)
PRECIPITATION: dict[str, tuple[str, str]] = {
    'snow': ('snow', 'road_snow'),
    'rain': ('rain', 'road_wetness'),
    'leaves': ('leaves', 'road_leaves'),
}
ROAD_PARAMETERS: tuple[str, ...] = tuple(road for _, road in PRECIPITATION.values())
DENSITY_FAMILIES: tuple[str, ...] = ('fog', 'dust')
FAMILIES: tuple[str, ...] = ('default', *PRECIPITATION, *DENSITY_FAMILIES)

_PLAIN_NAME = re.compile(r'^[A-Za-z0-9][A-Za-z0-9_.-]{0,127}$')


@dataclass(frozen=True)
class SequenceSpec:
    """What a sequence id stands for: the world to drive and the weather to render."""

    id: str
    world: str
    family: str
    level: int
    weather: WeatherParams

    @property
    def is_catalog(self) -> bool:
        return self.id in CATALOG_IDS


def check_plain_name(name: str, what: str = 'sequence id') -> str:
    """Refuse names that could escape the data root (``/``, ``..``, hidden, empty, odd chars)."""
    if not isinstance(name, str) or not _PLAIN_NAME.match(name) or '..' in name:
        raise CatalogError(
            f'{what} {name!r} is not a plain name (letters, digits, _ . -; no "/" or "..")')
    return name


def _valid_forms() -> str:
    return ('valid ids: urban_default, urban_{snow,rain,leaves}[_{0,25,50,75,100}], '
            'urban_{fog,dust}_{25,50,75,100}, terrain_default, terrain_{snow,rain,leaves}, '
            'terrain_{fog,dust}_{25,50,75,100} (run `player --list`)')


def _weather_for(world: str, family: str, level: int) -> WeatherParams:
    if family == 'default':
        return WeatherParams()
    if family in PRECIPITATION:
        falling, road = PRECIPITATION[family]
        return WeatherParams().with_values(**{falling: FALLING_INTENSITY, road: level / 100.0})
    return WeatherParams().with_values(**{family: level / 100.0})


def parse_sequence_id(seq_id: str) -> SequenceSpec:
    """Parse a catalog id; anything outside the 36 gets an error listing the valid forms."""
    check_plain_name(seq_id)
    parts = seq_id.split('_')
    if len(parts) not in (2, 3) or parts[0] not in WORLDS or parts[1] not in FAMILIES:
        raise CatalogError(f'unknown sequence id {seq_id!r}; {_valid_forms()}')
    world, family = parts[0], parts[1]
    if len(parts) == 3:
        if not parts[2].isdigit() or parts[2] != str(int(parts[2])):
            raise CatalogError(f'sequence id {seq_id!r}: level {parts[2]!r} is not a whole '
                               f'percentage; {_valid_forms()}')
        level = int(parts[2])
    else:
        level = 0
    if family == 'default':
        ok = len(parts) == 2
    elif family in PRECIPITATION:
        ok = level == 0 if world == 'terrain' else level in (0, *LEVELS)
        ok = ok and not (world == 'terrain' and len(parts) == 3)
    else:
        ok = len(parts) == 3 and level in LEVELS
    if not ok:
        raise CatalogError(f'sequence id {seq_id!r} is not in the catalog; {_valid_forms()}')
    canonical = '_'.join(parts[:2]) if family in PRECIPITATION and level == 0 else seq_id
    return SequenceSpec(canonical, world, family, level, _weather_for(world, family, level))


def _build_catalog() -> tuple[SequenceSpec, ...]:
    ids: list[str] = []
    for world in WORLDS:
        ids.append(f'{world}_default')
        for family in PRECIPITATION:
            ids.append(f'{world}_{family}')
            if world == 'urban':
                ids.extend(f'{world}_{family}_{level}' for level in LEVELS)
        for family in DENSITY_FAMILIES:
            ids.extend(f'{world}_{family}_{level}' for level in LEVELS)
    return tuple(parse_sequence_id(i) for i in ids)


CATALOG: tuple[SequenceSpec, ...] = _build_catalog()
CATALOG_IDS: frozenset[str] = frozenset(spec.id for spec in CATALOG)


def check_world_weather(world: str, weather: WeatherParams) -> WeatherParams:
    """Refuse road cover on terrain: it has no roads, so the value would silently do nothing."""
    if world == 'terrain' and weather.has_road_cover:
        names = [n for n in ROAD_PARAMETERS if getattr(weather, n) > 0]
        raise CatalogError(f'weather {", ".join(names)} > 0 on terrain: terrain has no roads '
                           '(road_wetness, road_snow, road_leaves are urban only)')
    return weather


def custom_sequence(name: str, world: str, weather: WeatherParams) -> SequenceSpec:
    """A free-form sequence beyond the catalog (``generate --weather ... --name``)."""
    check_plain_name(name, 'sequence name')
    if world not in WORLDS:
        raise CatalogError(f'unknown world {world!r}; valid: {", ".join(WORLDS)}')
    return SequenceSpec(name, world, 'custom', 0, check_world_weather(world, weather))


def expand_ids(text: str) -> list[SequenceSpec]:
    """``all``, ``urban``/``terrain`` (every id of a world) or a comma list, in catalog order."""
    text = text.strip()
    if text == 'all':
        return list(CATALOG)
    if text in WORLDS:
        return [spec for spec in CATALOG if spec.world == text]
    specs = [parse_sequence_id(item.strip()) for item in text.split(',') if item.strip()]
    if not specs:
        raise CatalogError(f'empty sequence list {text!r}; {_valid_forms()}')
    seen: set[str] = set()
    return [s for s in specs if not (s.id in seen or seen.add(s.id))]
