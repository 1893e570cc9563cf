"""The launch files are valid for a real Jazzy install, checked without ``launch`` installed.

``launch``/``launch_ros`` are not on PyPI, so the files are read as Python syntax trees: every
``Node`` names an executable of setup.py, every parameter it sets is declared in that node's
``config/*.yaml``, every remapped name is a topic the node really uses, every
``LaunchConfiguration`` is declared, and included launch files exist and declare what they are
given.  Where the real ``launch`` exists (a ROS install, or the tools ``scripts/ros2_tools``
builds) the descriptions are also really built.
"""

from __future__ import annotations

import ast
from dataclasses import dataclass, field
import importlib.util
from pathlib import Path
import re

import pytest
from vslam_weather_ros.topics import TOPICS
import yaml

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_DIR = ROOT / 'launch'
REQUIRED = ('play.launch.py', 'sim.launch.py', 'record.launch.py', 'play_with_slam.launch.py')
ALLOWED_IMPORTS = {'os', 'runpy', 'launch', 'launch_ros', 'ament_index_python'}
OUR_TOPICS = {TOPICS.left_image, TOPICS.right_image, TOPICS.left_info, TOPICS.right_info,
              TOPICS.odom}
#: Topics each of our executables subscribes or publishes (what a remap may rename).
NODE_TOPICS = {'player': OUR_TOPICS, 'sim': OUR_TOPICS, 'recorder': set(),
               'stereo_vo': OUR_TOPICS - {TOPICS.odom} | {'/vo/odom'}}


def setup_executables() -> set[str]:
    text = (ROOT / 'setup.py').read_text()
    block = text[text.index('EXECUTABLES = {'):text.index('}', text.index('EXECUTABLES = {'))]
    return set(re.findall(r"'(\w+)': 'vslam_weather_ros\.", block))


def config_parameters(name: str) -> dict[str, dict]:
    data = yaml.safe_load((ROOT / 'config' / name).read_text())
    return {node: body['ros__parameters'] for node, body in data.items()}


@dataclass
class LaunchFile:
    """What a launch file declares and uses, read from its syntax tree."""

    path: Path
    tree: ast.Module
    constants: dict[str, str] = field(default_factory=dict)
    arguments: dict[str, str] = field(default_factory=dict)
    configurations: set[str] = field(default_factory=set)
    nodes: list[ast.Call] = field(default_factory=list)
    includes: list[ast.Call] = field(default_factory=list)

    @classmethod
    def read(cls, path: Path) -> LaunchFile:
        lf = cls(path, ast.parse(path.read_text(), filename=str(path)))
        for node in ast.walk(lf.tree):
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and all(
                    isinstance(t, ast.Name) for t in node.targets):
                for target in node.targets:
                    lf.constants[target.id] = node.value.value
        for node in ast.walk(lf.tree):
            if isinstance(node, ast.Assign) and any(
                    isinstance(t, ast.Name) and t.id.lower() == 'arguments'
                    for t in node.targets):
                for elt in node.value.elts:
                    name, default = elt.elts[0].value, lf.value(elt.elts[1])
                    assert name not in lf.arguments, f'{path.name}: {name} declared twice'
                    lf.arguments[name] = default
            if isinstance(node, ast.Call):
                fn = node.func.id if isinstance(node.func, ast.Name) else getattr(
                    node.func, 'attr', '')
                if fn in ('LaunchConfiguration', 'arg') and node.args:
                    lf.configurations.add(node.args[0].value)
                elif fn == 'Node':
                    lf.nodes.append(node)
                elif fn == 'IncludeLaunchDescription':
                    lf.includes.append(node)
                elif fn == 'DeclareLaunchArgument' and isinstance(node.args[0], ast.Constant):
                    lf.arguments[node.args[0].value] = ''
        return lf

    def value(self, node: ast.AST) -> object:
        """A literal, a module constant, or ``os.path.join(share, ...)`` as a repo path."""
        if isinstance(node, ast.Constant):
            return node.value
        if isinstance(node, ast.Name) and node.id in self.constants:
            return self.constants[node.id]
        if isinstance(node, ast.Call) and getattr(node.func, 'attr', '') == 'join':
            parts = [self.value(a) for a in node.args[1:]]
            if all(isinstance(p, str) for p in parts):
                return str(ROOT.joinpath(*parts))
        if isinstance(node, ast.JoinedStr):
            return None
        if isinstance(node, ast.Call) and getattr(node.func, 'id', '') in (
                'LaunchConfiguration', 'arg'):
            return ('$', node.args[0].value)
        return None

    def resolve(self, node: ast.AST) -> object:
        """Like :meth:`value`, with launch arguments replaced by their defaults."""
        v = self.value(node)
        if isinstance(v, tuple) and v[0] == '$':
            return self.arguments[v[1]]
        return v

    def kwarg(self, call: ast.Call, name: str) -> ast.AST | None:
        return next((k.value for k in call.keywords if k.arg == name), None)


@pytest.fixture(scope='module')
def launch_files() -> dict[str, LaunchFile]:
    return {p.name: LaunchFile.read(p) for p in sorted(LAUNCH_DIR.glob('*.launch.py'))}


def test_required_launch_files_exist(launch_files: dict[str, LaunchFile]) -> None:
    assert set(REQUIRED) <= set(launch_files)


@pytest.mark.parametrize('name', REQUIRED)
def test_structure_and_imports(launch_files: dict[str, LaunchFile], name: str) -> None:
    lf = launch_files[name]
    funcs = [n.name for n in lf.tree.body if isinstance(n, ast.FunctionDef)]
    assert 'generate_launch_description' in funcs
    for node in ast.walk(lf.tree):
        if isinstance(node, (ast.Import, ast.ImportFrom)):
            mods = [node.module] if isinstance(node, ast.ImportFrom) else [
                a.name for a in node.names]
            for mod in mods:
                assert mod.split('.')[0] in ALLOWED_IMPORTS, f'{name} imports {mod}'
    undeclared = lf.configurations - set(lf.arguments)
    assert not undeclared, f'{name}: LaunchConfiguration without DeclareLaunchArgument: ' \
        f'{sorted(undeclared)}'
    for required in ('use_sim_time',):
        assert required in lf.arguments, f'{name} lacks {required}'


@pytest.mark.parametrize('name', REQUIRED)
def test_nodes_reference_real_executables_parameters_and_topics(
        launch_files: dict[str, LaunchFile], name: str) -> None:
    lf = launch_files[name]
    executables = setup_executables()
    for call in lf.nodes:
        package = lf.resolve(lf.kwarg(call, 'package'))
        executable = lf.resolve(lf.kwarg(call, 'executable'))
        node_name = lf.resolve(lf.kwarg(call, 'name'))
        assert package == 'vslam_weather_ros', (name, package)
        assert executable in executables, f'{name}: no executable {executable!r} in setup.py'
        params = lf.kwarg(call, 'parameters')
        assert isinstance(params, ast.List), f'{name}: {executable} has no parameters list'
        files = [lf.resolve(e) for e in params.elts if not isinstance(e, ast.Dict)]
        declared: set[str] = {'use_sim_time'}
        for path in files:
            assert isinstance(path, str) and Path(path).is_file(), f'{name}: {path}'
            assert Path(path).parent == ROOT / 'config', path
            by_node = config_parameters(Path(path).name)
            assert node_name in by_node, f'{path} has no section {node_name!r}'
            declared |= set(by_node[node_name])
        for d in (e for e in params.elts if isinstance(e, ast.Dict)):
            keys = {k.value for k in d.keys}
            assert keys <= declared, f'{name}: {executable} gets unknown parameters ' \
                f'{sorted(keys - declared)}'
        remaps = lf.kwarg(call, 'remappings')
        for pair in (remaps.elts if remaps is not None else []):
            src, dst = (lf.resolve(e) for e in pair.elts)
            ours = src if src in OUR_TOPICS | {'/vo/odom'} else dst
            assert ours in NODE_TOPICS[executable], f'{name}: {executable} remaps {src}->{dst}'
            assert all(isinstance(t, str) and t.startswith('/') for t in (src, dst))


def _sources(lf: LaunchFile) -> dict[str, str]:
    """record.launch.py's ``SOURCES`` mapping (source:= value -> launch file)."""
    for node in lf.tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == 'SOURCES' for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f'{lf.path.name} has no SOURCES mapping')


def test_record_source_values_are_the_documented_ones(
        launch_files: dict[str, LaunchFile]) -> None:
    """``source:=player`` once matched nothing (the include compared against 'play')."""
    lf = launch_files['record.launch.py']
    (source_doc,) = [elt.elts[2].value for node in ast.walk(lf.tree)
                     if isinstance(node, ast.Assign) and any(
                         isinstance(t, ast.Name) and t.id == 'ARGUMENTS' for t in node.targets)
                     for elt in node.value.elts if elt.elts[0].value == 'source']
    documented = set(re.findall(r'\b(none|sim|player|play)\b', source_doc.split(':')[0]))
    assert documented == {'none', 'sim', 'player'}, source_doc
    assert set(_sources(lf)) == documented - {'none'}
    for kind, launch_file in _sources(lf).items():
        assert launch_file in launch_files, kind


@pytest.mark.parametrize('name', REQUIRED)
def test_includes_exist_and_declare_what_they_get(launch_files: dict[str, LaunchFile],
                                                  name: str) -> None:
    lf = launch_files[name]
    for call in lf.includes:
        source = call.args[0]
        assert isinstance(source, ast.Call)
        target = source.args[0]
        if isinstance(target, ast.Call) and isinstance(target.args[-1], ast.Name):
            paths = list(_sources(lf).values())  # record.launch.py: one include per source
        else:
            paths = [Path(lf.value(target)).name]
        given = lf.kwarg(call, 'launch_arguments')
        keys = {k.value for k in given.func.value.keys if k is not None} \
            if given is not None else set()  # a ** splat (per-source extras) is skipped
        for p in paths:
            assert p in launch_files, f'{name} includes missing {p}'
            missing = keys - set(launch_files[p].arguments)
            assert not missing, f'{name} passes {sorted(missing)} that {p} does not declare'


def test_slam_defaults_are_our_vo(launch_files: dict[str, LaunchFile]) -> None:
    lf = launch_files['play_with_slam.launch.py']
    args = lf.arguments
    assert args['slam_executable'] in setup_executables()
    assert Path(args['slam_params']).name == 'stereo_vo.yaml'
    assert args['slam_name'] in config_parameters('stereo_vo.yaml')
    assert args['slam_odom'] == '/vo/odom'
    for cam in ('left', 'right'):
        assert args[f'slam_{cam}_image'] == TOPICS.image(cam)
        assert args[f'slam_{cam}_info'] == TOPICS.info(cam)


def test_slam_recorder_waits_for_a_slow_slam_node(launch_files: dict[str, LaunchFile]) -> None:
    """slam_odom's type is learned from the graph: the recorder must outwait a SLAM start-up.

    ORB-SLAM3-class nodes load a vocabulary for many seconds before they advertise; with
    recorder.yaml's 5 s the recorder gave up and nothing was recorded.
    """
    lf = launch_files['play_with_slam.launch.py']
    (rec,) = [n for n in lf.nodes if lf.value(lf.kwarg(n, 'executable')) == 'recorder']
    params = next(d for d in lf.kwarg(rec, 'parameters').elts if isinstance(d, ast.Dict))
    values = {k.value: v for k, v in zip(params.keys, params.values)}
    assert 'discovery_timeout' in values
    timeout = values['discovery_timeout']
    assert isinstance(timeout, ast.Call) and timeout.func.id == 'ParameterValue'
    assert float(lf.resolve(timeout.args[0])) >= 60.0


def test_installed_share_has_launch_and_config_files() -> None:
    from ament_index_python.packages import get_package_share_directory

    share = Path(get_package_share_directory('vslam_weather_ros'))
    for name in REQUIRED:
        assert (share / 'launch' / name).is_file(), f'{name} not installed: rebuild (colcon)'
    assert (share / 'config' / 'stereo_vo.yaml').is_file()


#: One argument of ``ros2 launch --show-args``: its quoted name, description lines, its default.
SHOWN_ARGUMENT = re.compile(r"^    '([^']+)':\n(?: {8}.*\n)*? {8}\(default: '(.*)'\)$", re.M)


@pytest.mark.parametrize('name', REQUIRED)
def test_really_loads_with_launch(launch_files: dict[str, LaunchFile], name: str) -> None:
    """Built by the real ``launch``: in this process where it is importable, else by the real
    ``ros2 launch --show-args`` (VSLAM_ROS2_TOOLS or a Jazzy install), whose argument list must
    be the file's declarations with the same defaults."""
    if importlib.util.find_spec('launch_ros') is not None:
        from launch import LaunchDescription
        from launch.launch_description_sources import PythonLaunchDescriptionSource

        desc = PythonLaunchDescriptionSource(str(LAUNCH_DIR / name)).get_launch_description(None)
        assert isinstance(desc, LaunchDescription)
        return
    from test.ros2_tools import run_ros2

    shown = run_ros2('launch', '--show-args', str(LAUNCH_DIR / name), timeout=60)
    assert shown.returncode == 0, f'ros2 launch --show-args {name}: {shown.stderr[-2000:]}'
    listed = dict(SHOWN_ARGUMENT.findall(shown.stdout))
    declared = launch_files[name].arguments
    assert set(declared) <= set(listed), f'{name}: not listed by launch: ' \
        f'{sorted(set(declared) - set(listed))}\n{shown.stdout}'
    for arg, default in declared.items():
        if isinstance(default, str) and default.startswith(f'{ROOT}/'):  # a file of our share
            default = f'share/vslam_weather_ros/{Path(default).relative_to(ROOT)}'
            assert listed[arg].endswith(default), f'{name}: {arg} is {listed[arg]!r} in launch'
        elif isinstance(default, str) and default:
            assert listed[arg] == default, f'{name}: {arg} defaults to {listed[arg]!r} in launch'


def _calls(lf: LaunchFile, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(lf.tree) if isinstance(n, ast.Call) and (
        getattr(n.func, 'id', None) == name or getattr(n.func, 'attr', None) == name)]


RULE = 'shutdown_after_exit'


def _shutdown_rules(lf: LaunchFile) -> dict[str, ast.Call]:
    """``launch_common()['shutdown_after_exit'](<node>, ...)`` calls, by the node's executable."""
    rules = {}
    for call in [n for n in ast.walk(lf.tree) if isinstance(n, ast.Call) and isinstance(
            n.func, ast.Subscript) and getattr(n.func.slice, 'value', '') == RULE]:
        target = call.args[0]
        assert isinstance(target, ast.Name)
        (assign,) = [n for n in ast.walk(lf.tree) if isinstance(n, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == target.id for t in n.targets)]
        rules[lf.value(lf.kwarg(assign.value, 'executable'))] = call
    return rules


def test_the_shared_rule_shuts_the_launch_down_after_an_exit() -> None:
    """launch_common.py: OnProcessExit(process) -> TimerAction(settle_s) -> Shutdown."""
    lf = LaunchFile.read(LAUNCH_DIR / 'launch_common.py')
    (on_exit,) = _calls(lf, 'OnProcessExit')
    assert isinstance(lf.kwarg(on_exit, 'target_action'), ast.Name)
    (timer,) = _calls(lf, 'TimerAction')
    assert getattr(lf.kwarg(timer, 'period'), 'id', None) == 'settle_s'
    (emit,) = _calls(lf, 'EmitEvent')
    assert getattr(lf.kwarg(emit, 'event').func, 'id', None) == 'Shutdown'


@pytest.mark.parametrize('name,executable', [('play.launch.py', 'player'),
                                             ('sim.launch.py', 'sim')])
def test_a_finite_source_can_shut_the_launch_down(launch_files: dict[str, LaunchFile],
                                                  name: str, executable: str) -> None:
    """The player's (sim's) exit -> settle_s -> Shutdown, if shutdown_when_done.

    Without it ``play_with_slam`` never ended (the SLAM node and the recorder kept running) and
    a CI job hung until killed, leaving the bag unfinished; ``record.launch.py source:=sim``
    likewise.
    """
    lf = launch_files[name]
    rule = _shutdown_rules(lf)[executable]
    condition = lf.kwarg(rule, 'condition')
    assert isinstance(condition, ast.Call) and condition.func.id == 'IfCondition'
    assert lf.value(condition.args[0]) == ('$', 'shutdown_when_done')
    assert lf.arguments['shutdown_when_done'] == 'false'  # plain playback: unchanged
    assert lf.value(lf.kwarg(rule, 'settle_s')) == ('$', 'settle_s')
    assert float(lf.arguments['settle_s']) >= 0


@pytest.mark.parametrize('name', ['record.launch.py', 'play_with_slam.launch.py'])
def test_the_recorder_is_required(launch_files: dict[str, LaunchFile], name: str) -> None:
    """A recorder that dies (bad out:=) ends the launch: the source would wait forever."""
    rule = _shutdown_rules(launch_files[name])['recorder']
    assert lf_settle(rule) is None  # at once


def lf_settle(rule: ast.Call) -> ast.AST | None:
    return next((k.value for k in rule.keywords if k.arg == 'settle_s'), None)


def test_record_ends_after_its_source(launch_files: dict[str, LaunchFile]) -> None:
    lf = launch_files['record.launch.py']
    assert lf.arguments['shutdown_when_done'] == 'true'
    (include,) = lf.includes
    given = lf.kwarg(include, 'launch_arguments').func.value
    passed = {k.value: lf.value(v) for k, v in zip(given.keys, given.values) if k is not None}
    assert passed['shutdown_when_done'] == ('$', 'shutdown_when_done')
    assert passed['settle_s'] == ('$', 'settle_s')


def test_play_with_slam_ends_by_itself_once_the_slam_output_is_quiet(
        launch_files: dict[str, LaunchFile]) -> None:
    """The player waits for slam_odom to go quiet (at most slam_settle_s), then the launch ends.

    A fixed settle time cut ORB-SLAM3 off with 25 of 300 pairs still queued (2026-12-22).
    """
    lf = launch_files['play_with_slam.launch.py']
    assert lf.arguments['shutdown_when_done'] == 'true'
    assert float(lf.arguments['slam_settle_s']) >= 30
    assert 0 < float(lf.arguments['slam_quiet_s']) < float(lf.arguments['slam_settle_s'])
    (include,) = lf.includes
    given = lf.kwarg(include, 'launch_arguments').func.value
    passed = {k.value: lf.value(v) for k, v in zip(given.keys, given.values)}
    assert passed['shutdown_when_done'] == ('$', 'shutdown_when_done')
    assert passed['settle_topic'] == ('$', 'slam_odom')
    assert passed['settle_quiet'] == ('$', 'slam_quiet_s')
    assert passed['settle_timeout'] == ('$', 'slam_settle_s')


def test_play_with_slam_waits_for_and_requires_the_slam_node(
        launch_files: dict[str, LaunchFile]) -> None:
    """The player must not play to nobody while the SLAM node still loads its vocabulary."""
    lf = launch_files['play_with_slam.launch.py']
    assert ('$', 'slam_executable') in _shutdown_rules(lf)
    (include,) = lf.includes
    given = lf.kwarg(include, 'launch_arguments').func.value
    (topics,) = [v for k, v in zip(given.keys, given.values) if k.value == 'wait_for_topics']
    text = ''.join(e.value for e in ast.walk(topics) if isinstance(e, ast.Constant) and
                   isinstance(e.value, str))
    assert TOPICS.left_image in text and TOPICS.right_image in text, text
