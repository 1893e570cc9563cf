"""``scripts/wheel_interfaces.py``: the CMake path repair, and the generated ``tf2_msgs`` is real.

The generated package must be wire-compatible with the ``tf2_msgs`` of a Jazzy install, or a TF
listener on another machine could not decode our ``/tf_static``: checked against rosbags' Jazzy
type store (an independent copy of the definitions) and by serializing with rclpy and decoding
with rosbags.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sysconfig
from types import ModuleType

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]

BUILD_EXPORT = """set_target_properties(x__rosidl_generator_py PROPERTIES
  INTERFACE_INCLUDE_DIRECTORIES "/opt/python/cp311-cp311/include/python3.11;\
/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include"
)
"""


@pytest.fixture(scope='module')
def wheel_interfaces() -> ModuleType:
    spec = importlib.util.spec_from_file_location('wheel_interfaces',
                                                  ROOT / 'scripts' / 'wheel_interfaces.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_fix_rewrites_build_machine_includes_once(tmp_path: Path,
                                                  wheel_interfaces: ModuleType) -> None:
    export = tmp_path / 'share' / 'x' / 'cmake' / 'export_x__rosidl_generator_pyExport.cmake'
    export.parent.mkdir(parents=True)
    export.write_text(BUILD_EXPORT)
    untouched = export.parent / 'xConfig.cmake'
    untouched.write_text('set(x_FOUND TRUE)\n')
    assert wheel_interfaces.fix_exported_cmake_paths(tmp_path) == [export]
    text = export.read_text()
    assert '/opt/python' not in text
    assert f'"{sysconfig.get_paths()["include"]};{np.get_include()}"' in text
    assert untouched.read_text() == 'set(x_FOUND TRUE)\n'
    assert wheel_interfaces.fix_exported_cmake_paths(tmp_path) == []  # idempotent
    assert not list(export.parent.glob('*.tmp'))


def test_fix_refuses_a_build_path_it_cannot_map(tmp_path: Path,
                                                wheel_interfaces: ModuleType) -> None:
    export = tmp_path / 'share' / 'y' / 'cmake' / 'yExport.cmake'
    export.parent.mkdir(parents=True)
    original = 'INTERFACE_LINK_LIBRARIES "/opt/python/cp311-cp311/lib/libpython3.11.so"\n'
    export.write_text(original)
    with pytest.raises(SystemExit, match=r'yExport\.cmake names build-machine path'):
        wheel_interfaces.fix_exported_cmake_paths(tmp_path)
    assert export.read_text() == original  # nothing half-written


def test_an_extra_package_without_package_xml_is_refused_before_any_build(
        tmp_path: Path, wheel_interfaces: ModuleType) -> None:
    """``--package`` (scripts/ros2_tools builds composition_interfaces with it): a wrong
    folder is one clear error, before pip or CMake run."""
    import sys

    src = tmp_path / 'composition_interfaces_typo'
    src.mkdir()
    with pytest.raises(SystemExit, match='no package.xml there'):
        wheel_interfaces.main(['--prefix', sys.prefix, '--work', str(tmp_path / 'w'),
                               '--package', str(src)])
    assert not (tmp_path / 'w').exists()


def test_generated_source_is_the_tfmessage_definition(tmp_path: Path,
                                                      wheel_interfaces: ModuleType) -> None:
    wheel_interfaces.write_tf2_msgs_source(tmp_path / 'tf2_msgs')
    assert (tmp_path / 'tf2_msgs' / 'msg' / 'TFMessage.msg').read_text() == \
        'geometry_msgs/TransformStamped[] transforms\n'
    assert '<name>tf2_msgs</name>' in (tmp_path / 'tf2_msgs' / 'package.xml').read_text()


def test_installed_tf2_msgs_matches_jazzy_on_the_wire() -> None:
    tf2_msgs = pytest.importorskip('tf2_msgs.msg', reason='tf2_msgs missing: ./scripts/setup')
    from geometry_msgs.msg import TransformStamped
    from rclpy.serialization import serialize_message
    from rosbags.typesys import get_typestore, Stores

    store = get_typestore(Stores.ROS2_JAZZY)
    _, fields = store.fielddefs['tf2_msgs/msg/TFMessage']
    assert [name for name, _ in fields] == ['transforms']
    assert tf2_msgs.TFMessage.get_fields_and_field_types() == {
        'transforms': 'sequence<geometry_msgs/TransformStamped>'}
    tf = TransformStamped()
    tf.header.frame_id, tf.child_frame_id = 'base_link', 'left_camera_optical_frame'
    tf.header.stamp.sec, tf.header.stamp.nanosec = 17, 5
    tf.transform.translation.y, tf.transform.rotation.w = 0.26, 1.0
    raw = serialize_message(tf2_msgs.TFMessage(transforms=[tf, tf]))
    decoded = store.deserialize_cdr(raw, 'tf2_msgs/msg/TFMessage')
    assert len(decoded.transforms) == 2
    got = decoded.transforms[1]
    assert (got.header.frame_id, got.child_frame_id) == ('base_link', 'left_camera_optical_frame')
    assert (got.header.stamp.sec, got.header.stamp.nanosec) == (17, 5)
    assert got.transform.translation.y == 0.26 and got.transform.rotation.w == 1.0


def test_tf2_msgs_loads_under_the_bootstrap_guard_of_another_venv(tmp_path: Path) -> None:
    """`ros2 launch` from the tools venv hands its guard and library path to our executables.

    The wheels' bootstrap skips its re-exec when ``_ROS_WHEELS_BOOTSTRAP_COMPLETE`` is set, so
    the sim node started by a real ``ros2 launch`` died on ``libtf2_msgs__rosidl_generator_py.so:
    cannot open shared object file`` (2026-12-18); ``scripts/setup``'s guard .pth fixes it.
    """
    import os
    import subprocess
    import sys

    if not (Path(sys.prefix) / 'lib' / 'libtf2_msgs__rosidl_generator_py.so').is_file():
        pytest.skip('tf2_msgs is not generated into this venv (a Jazzy install provides it)')
    env = dict(os.environ, _ROS_WHEELS_BOOTSTRAP_COMPLETE='1', LD_LIBRARY_PATH=str(tmp_path))
    code = ('from tf2_msgs.msg import TFMessage; type(TFMessage).__import_type_support__(); '
            'print(type(TFMessage)._TYPE_SUPPORT is not None)')
    res = subprocess.run([sys.executable, '-c', code], env=env, capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0 and res.stdout.strip() == 'True', res.stderr[-1500:]


def test_ros2_tools_refuses_an_existing_folder_and_bad_arguments(tmp_path: Path) -> None:
    """``scripts/ros2_tools`` (the real ros2 CLI for a wheels install; needs GitHub or mirrors,
    so CI runs only its refusals): it never builds into a folder that exists."""
    import subprocess

    script = str(ROOT / 'scripts' / 'ros2_tools')
    kept = tmp_path / 'tools'
    kept.mkdir()
    (kept / 'mine.txt').write_text('user data')
    for args, message in ((['--help'], None), ([str(kept)], 'exists; choose a new folder'),
                          ([], 'usage: scripts/ros2_tools DIR'),
                          (['--frobnicate', str(tmp_path / 'x')], 'unknown option --frobnicate'),
                          ([str(tmp_path / 'y'), '--mirrors', str(tmp_path / 'none')],
                           'no such folder')):
        res = subprocess.run(['bash', script, *args], capture_output=True, text=True, timeout=30)
        if message is None:
            assert res.returncode == 0 and 'ros2_tools DIR' in res.stdout, res
        else:
            assert res.returncode == 2 and message in res.stderr, (args, res.stderr)
    assert [p.name for p in kept.iterdir()] == ['mine.txt']
    assert not (tmp_path / 'x').exists() and not (tmp_path / 'y').exists()
