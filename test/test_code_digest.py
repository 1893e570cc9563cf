"""The two render digests: simulator code, and each weather's physics (sim/code_digest.py).

A whole-route ORB-SLAM3 row costs ~20 min; recalibrating one fog level must make the fog rows
stale and nothing else, and a change of the renderer's code must still make every row stale.
"""

from __future__ import annotations

import ast
from pathlib import Path
import re
import shutil

import pytest

from vslam_weather_ros.catalog import CATALOG, parse_sequence_id
from vslam_weather_ros.sim import code_digest, weather_model
from vslam_weather_ros.sim.code_digest import weather_code_digest

SIM = Path(code_digest.__file__).resolve().parent
PACKAGE = SIM.parent


def test_every_catalog_weather_has_its_own_digest_and_it_is_stable() -> None:
    digests = {spec.id: weather_code_digest(spec.weather) for spec in CATALOG}
    weathers = {spec.weather for spec in CATALOG}  # terrain_X has the weather of urban_X
    assert len(set(digests.values())) == len(weathers) == 24
    assert digests == {spec.id: weather_code_digest(spec.weather) for spec in CATALOG}


def test_a_retuned_fog_level_changes_the_fog_digests_only(
        monkeypatch: pytest.MonkeyPatch) -> None:
    before = {spec.id: weather_code_digest(spec.weather) for spec in CATALOG}
    table = dict(weather_model.FOG_VISIBILITY_M)
    table[0.5] *= 2.0  # fog 50 % twice as clear; 25, 75 and 100 % are rows of their own
    monkeypatch.setattr(weather_model, 'FOG_VISIBILITY_M', tuple(table.items()))
    changed = {i for i, d in before.items()
               if weather_code_digest(parse_sequence_id(i).weather) != d}
    assert changed == {'urban_fog_50', 'terrain_fog_50'}


def test_a_renderer_constant_changes_the_digest_of_the_weathers_using_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    leaves = parse_sequence_id('urban_leaves_50').weather
    before = weather_code_digest(leaves)
    monkeypatch.setattr(weather_model, 'LEAF_COLOURS', weather_model.LEAF_COLOURS[:-1])
    assert weather_code_digest(leaves) != before


MODULE = 'vslam_weather_ros.sim.weather_model'


def _names_imported_from_weather_model(path: Path) -> set[str]:
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom) and node.module == MODULE:
            names.update(alias.name for alias in node.names)
        if isinstance(node, ast.Import) and any(a.name.endswith('weather_model')
                                                for a in node.names):
            names.add('*module*')
        if isinstance(node, ast.ImportFrom) and node.module == 'vslam_weather_ros.sim' and \
                any(alias.name == 'weather_model' for alias in node.names):
            names.add('*module*')
    return names


def test_the_renderer_takes_from_weather_model_only_what_the_weather_digest_covers() -> None:
    """The code digest leaves weather_model.py out; that is exact only if every other module
    gets from it the model (by value), its types, or a constant digested by value."""
    allowed = {'weather_model', 'WeatherModel', 'Atmosphere', 'ParticleSpecies', 'RoadCover',
               'Lighting', *code_digest.RENDER_CONSTANTS}
    offenders = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        if path.parent == SIM and path.name in (code_digest.WEATHER_TABLE_SOURCE,
                                                'code_digest.py'):
            continue
        extra = _names_imported_from_weather_model(path) - allowed
        if extra:
            offenders[str(path.relative_to(PACKAGE))] = sorted(extra)
    assert not offenders, f'not covered by weather_code_digest: {offenders}'


def test_the_code_digest_follows_every_simulator_source_but_the_weather_table(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    copy = tmp_path / 'vslam_weather_ros' / 'sim'
    shutil.copytree(SIM, copy, ignore=shutil.ignore_patterns('__pycache__'))
    monkeypatch.setattr(code_digest, '_SIM_SOURCES', copy)

    def digest() -> str:
        code_digest.world_code_digest.cache_clear()
        return code_digest.world_code_digest()

    try:
        original = digest()
        with (copy / code_digest.WEATHER_TABLE_SOURCE).open('a') as table:
            table.write('\n# retuned\n')
        assert digest() == original
        with (copy / code_digest.DIGEST_SOURCE).open('a') as table:
            table.write('\n# a new render equivalence\n')
        assert digest() == original
        with (copy / 'atmosphere.py').open('a') as renderer:
            renderer.write('\n# a comment counts too\n')
        assert digest() != original
    finally:
        code_digest.world_code_digest.cache_clear()


def test_code_that_renders_as_an_earlier_digest_carries_that_digest(
        monkeypatch: pytest.MonkeyPatch) -> None:
    source = code_digest.source_digest()
    monkeypatch.setattr(code_digest, 'RENDER_EQUIVALENT', {source: '0123456789abcdef'})
    code_digest.world_code_digest.cache_clear()
    try:
        assert code_digest.world_code_digest() == '0123456789abcdef'
        monkeypatch.setattr(code_digest, 'RENDER_EQUIVALENT', {})
        code_digest.world_code_digest.cache_clear()
        assert code_digest.world_code_digest() == source
    finally:
        code_digest.world_code_digest.cache_clear()


def test_render_equivalences_point_at_first_digests_only() -> None:
    """No chains: a digest that is itself mapped elsewhere would split one render in two."""
    table = code_digest.RENDER_EQUIVALENT
    assert not set(table.values()) & set(table), 'an equivalence points at a mapped digest'
    hex16 = re.compile('[0-9a-f]{16}')
    assert all(hex16.fullmatch(d) for pair in table.items() for d in pair), table
