"""Catalog ids, weather parameters and data-root resolution."""

from __future__ import annotations

from pathlib import Path
from test.helpers import make_native_sequence

import pytest
from vslam_weather_ros import catalog, paths
from vslam_weather_ros.errors import CatalogError, SequenceError, WeatherError
from vslam_weather_ros.weather import WeatherParams


def test_catalog_has_the_papers_36_sequences() -> None:
    ids = [s.id for s in catalog.CATALOG]
    assert len(ids) == len(set(ids)) == 36
    assert sum(s.world == 'urban' for s in catalog.CATALOG) == 24
    assert 'terrain_dust_50' in ids and 'urban_leaves_100' in ids and 'terrain_snow' in ids


@pytest.mark.parametrize('seq_id, expected', [
    ('urban_default', WeatherParams()),
    ('urban_fog_75', WeatherParams(fog=0.75)),
    ('terrain_dust_100', WeatherParams(dust=1.0)),
    ('urban_rain_25', WeatherParams(rain=catalog.FALLING_INTENSITY, road_wetness=0.25)),
    ('urban_snow', WeatherParams(snow=catalog.FALLING_INTENSITY)),
    ('terrain_leaves', WeatherParams(leaves=catalog.FALLING_INTENSITY)),
])
def test_ids_map_onto_weather(seq_id: str, expected: WeatherParams) -> None:
    assert catalog.parse_sequence_id(seq_id).weather == expected


def test_level_zero_is_the_canonical_short_id() -> None:
    assert catalog.parse_sequence_id('urban_snow_0').id == 'urban_snow'


@pytest.mark.parametrize('bad', ['terrain_snow_25', 'urban_fog_30', 'urban_fog', 'moon_default',
                                 'urban_default_50', 'urban_rain_025', 'urban_hail_50'])
def test_unknown_ids_list_valid_forms(bad: str) -> None:
    with pytest.raises(CatalogError, match=r'valid ids: urban_default, .*terrain_\{fog,dust\}'):
        catalog.parse_sequence_id(bad)


@pytest.mark.parametrize('bad', ['../urban_default', 'a/b', '.hidden', '', 'x..y'])
def test_ids_are_plain_names(bad: str) -> None:
    with pytest.raises(CatalogError, match='not a plain name'):
        catalog.parse_sequence_id(bad)


def test_expand_ids() -> None:
    assert len(catalog.expand_ids('all')) == 36
    assert len(catalog.expand_ids('terrain')) == 12
    assert [s.id for s in catalog.expand_ids('urban_fog_25, urban_default,urban_fog_25')] == [
        'urban_fog_25', 'urban_default']


def test_weather_parse_and_validation() -> None:
    w = WeatherParams.parse('rain=0.5, road_wetness=0.25')
    assert (w.rain, w.road_wetness, w.fog) == (0.5, 0.25, 0.0)
    assert WeatherParams.parse(w.to_string()) == w
    assert WeatherParams.parse('clear').is_clear
    with pytest.raises(WeatherError, match=r'fog=1.5 is outside \[0, 1\]'):
        WeatherParams.parse('fog=1.5')
    with pytest.raises(WeatherError, match="unknown weather parameter 'hail'"):
        WeatherParams.parse('hail=0.2')
    with pytest.raises(WeatherError, match="rain='x' is not a number"):
        WeatherParams.parse('rain=x')
    with pytest.raises(WeatherError, match='not name=value'):
        WeatherParams.parse('rain')
    with pytest.raises(WeatherError, match='nan'):
        WeatherParams(dust=float('nan'))


def test_data_root_order(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv('VSLAM_WEATHER_DATA', str(tmp_path / 'env'))
    assert paths.data_root(None) == tmp_path / 'env'
    assert paths.data_root(tmp_path / 'cli') == tmp_path / 'cli'
    monkeypatch.delenv('VSLAM_WEATHER_DATA')
    monkeypatch.setenv('XDG_DATA_HOME', str(tmp_path / 'xdg'))
    assert paths.data_root(None) == tmp_path / 'xdg' / 'vslam_weather_ros'


def test_resolve_and_list(tmp_path: Path) -> None:
    make_native_sequence(tmp_path / 'urban_default', frames=1)
    (tmp_path / 'terrain_fog_50.mcap').write_bytes(b'\x89MCAP0\r\n')
    (tmp_path / '.urban_fog_25.partial-1').mkdir()
    found = paths.list_local(tmp_path)
    kinds = {k: v.kind for k, v in found.items()}
    assert kinds == {'urban_default': 'native', 'terrain_fog_50': 'bag'}
    assert paths.resolve_sequence('urban_default', tmp_path).kind == 'native'
    with pytest.raises(SequenceError, match=r"'terrain_dust_50' not found under .*present: "
                                            r'terrain_fog_50, urban_default; make it with'):
        paths.resolve_sequence('terrain_dust_50', tmp_path)


def test_bags_folder_is_listed_where_it_is_looked_up(tmp_path: Path) -> None:
    """``<root>/bags/<id>`` resolves, so ``player --list`` shows it and the error names it."""
    bag = tmp_path / 'bags' / 'urban_rain_25'
    bag.mkdir(parents=True)
    (bag / 'metadata.yaml').write_text('rosbag2_bagfile_information: {}\n')
    assert paths.resolve_sequence('urban_rain_25', tmp_path).path == bag
    assert paths.list_local(tmp_path) == {
        'urban_rain_25': paths.LocatedSequence('urban_rain_25', bag, 'bag')}
    with pytest.raises(SequenceError, match=r'looked for urban_snow, urban_snow\.mcap, '
                                            r'urban_snow_bag, bags/urban_snow\)'):
        paths.resolve_sequence('urban_snow', tmp_path)


def test_road_cover_on_terrain_is_refused_not_silently_ignored() -> None:
    with pytest.raises(CatalogError, match='road_snow > 0 on terrain: terrain has no roads'):
        catalog.custom_sequence('x', 'terrain', WeatherParams(snow=0.5, road_snow=0.5))
    wet = WeatherParams(rain=0.5, road_wetness=0.5)
    assert catalog.custom_sequence('x', 'urban', wet).weather == wet


def test_level_zero_id_finds_the_canonical_folder(tmp_path: Path) -> None:
    make_native_sequence(tmp_path / 'urban_rain', frames=1)
    assert paths.resolve_sequence('urban_rain_0', tmp_path).path == tmp_path / 'urban_rain'
