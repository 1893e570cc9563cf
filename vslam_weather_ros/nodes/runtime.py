"""The one ``main()`` pattern every node uses, and how every node stops.

``rclpy.init`` -> build the node from CLI flags -> spin (or the node's own ``run``) -> stop ->
``destroy_node`` + ``try_shutdown``.  Known errors (:class:`VslamWeatherError`) become one line
on stderr and exit code 1; bad CLI flags exit 2 (argparse); anything else keeps its traceback
because it is a bug.

Stopping.  A node ends on SIGINT (Ctrl-C: a terminal signals the whole process group, and
``ros2 launch`` may send its own SIGINT a few ms later), on SIGTERM (``docker stop``,
Kubernetes, ``timeout``, and ``ros2 launch`` 5 s after its SIGINT) or on an rclpy shutdown from
elsewhere in the process.  rclpy's own handlers turn SIGINT into a KeyboardInterrupt raised
wherever the main thread happens to be: inside ``Recorder.close()`` (a half-written bag, exit
0) or inside ``publisher.destroy()`` (a traceback).  So :func:`run_node` installs
:data:`STOP` instead: the first SIGINT/SIGTERM only *requests* the stop; the node's loops
poll :func:`running`, leave, and finish their work (the recorder closes its files) out of reach
of any exception; later signals are counted and absorbed.  Only SIGKILL (launch's, 10 s after
its SIGINT) can cut the finalisation short.  The exit code after a stop is the node's normal
one: 0, or 1 when finishing failed (e.g. the disk filled up).

Orphaned.  ``ros2 launch`` (Jazzy) does not pass SIGTERM on: it logs "using SIGTERM can result
in orphaned processes" and exits, and its children ran on (``timeout ros2 launch``, ``docker
stop``: the recorder was later killed with its bag unfinished).  A node started by the ``ros2``
CLI (``ros2 launch``/``ros2 run``; or any parent with ``VSLAM_WEATHER_STOP_WITH_PARENT=1``)
therefore also stops, like on SIGINT, as soon as its parent process is gone.

Output at the end goes through :func:`say`, which never blocks on a reader that stopped
reading (a full stdout pipe would otherwise hang the process after its files were closed).
"""

from __future__ import annotations

import argparse
import os
import signal
import stat
import sys
import threading
import time
from typing import Any, Callable, Protocol, Sequence, TextIO

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from vslam_weather_ros.errors import ParameterError, VslamWeatherError
from vslam_weather_ros.nodes.dds_profile import use_package_profile

#: What ends a node cleanly: Ctrl-C and the polite kill.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
#: Longest wait of a spin step, i.e. how late a node notices a stop request.
SPIN_STEP_S = 0.1
#: ``1``: stop when the parent process exits; ``0``: never; unset: when the parent is ``ros2``.
ENV_STOP_WITH_PARENT = 'VSLAM_WEATHER_STOP_WITH_PARENT'


class RunnableNode(Protocol):
    """A node that drives itself (player, sim) instead of being spun; returns its exit code."""

    def run(self) -> int: ...


class StopRequest:
    """The process's stop request: set by the first SIGINT/SIGTERM, or by :meth:`request`.

    The handler only records the request: it never raises, so no ``KeyboardInterrupt`` can
    land inside a finalisation.  Signals after the first are counted and otherwise ignored
    (not by switching to SIG_IGN: a signal pending at that moment makes CPython raise
    ``OSError: Signal N ignored due to race condition`` in the main thread).
    """

    def __init__(self) -> None:
        self._event = threading.Event()
        self.reason = ''
        self.absorbed = 0
        self._parent: int | None = None

    def watch_parent(self) -> None:
        """Stop (reason 'parent exited') once the parent that started us is gone; see above."""
        wanted = os.environ.get(ENV_STOP_WITH_PARENT, '')
        if wanted == '1' or (wanted != '0' and _started_by_ros2_cli()):
            self._parent = os.getppid()

    def check_parent(self) -> None:
        if self._parent is not None and os.getppid() != self._parent:
            self._parent = None
            self.request('parent exited')

    def install(self) -> bool:
        """Take over SIGINT and SIGTERM (main thread only; returns whether it could)."""
        if threading.current_thread() is not threading.main_thread():
            return False
        for sig in STOP_SIGNALS:
            signal.signal(sig, self._on_signal)
        return True

    def _on_signal(self, signum: int, frame: object) -> None:
        if self._event.is_set():
            self.absorbed += 1
            return
        self.request(signal.Signals(signum).name)

    def ignore_from_now_on(self) -> None:
        """SIG_IGN for both, for the last moments of a process whose work is done.

        Python's finalisation resets its own handlers to SIG_DFL but leaves SIG_IGN alone.  A
        signal that arrived just before the switch is processed in here (any call checks),
        where the "ignored due to race condition" OSError it would cause is caught.
        """
        try:
            for sig in STOP_SIGNALS:
                signal.signal(sig, signal.SIG_IGN)
            signal.getsignal(signal.SIGINT)
        except OSError:
            pass

    def request(self, reason: str) -> None:
        if not self._event.is_set():
            self.reason = reason
            self._event.set()

    @property
    def requested(self) -> bool:
        return self._event.is_set()

    def wait(self, timeout_s: float) -> bool:
        """Sleep up to ``timeout_s``; True as soon as a stop is requested."""
        return self._event.wait(timeout_s)

    def clear(self) -> None:
        """Forget a request (a process that runs several nodes one after the other)."""
        self._event.clear()
        self.reason = ''
        self.absorbed = 0
        self._parent = None


STOP = StopRequest()


def _started_by_ros2_cli() -> bool:
    """Whether our parent is ``ros2 launch``/``ros2 run`` (a Python running ``ros2``)."""
    try:
        with open(f'/proc/{os.getppid()}/cmdline', 'rb') as f:
            argv = f.read().split(b'\0')
    except OSError:
        return False
    return any(os.path.basename(arg) in (b'ros2', b'launch_test') for arg in argv[:3])


def running(context: Context | None = None) -> bool:
    """Go on? False once a stop was requested or the rclpy context was shut down."""
    STOP.check_parent()
    return not STOP.requested and rclpy.ok(context=context)


def stop_reason(context: Context | None = None) -> str:
    """Why the node stopped: the signal's name, 'external shutdown', or ''."""
    if STOP.requested:
        return STOP.reason
    return '' if rclpy.ok(context=context) else 'external shutdown'


def spin_once(executor: SingleThreadedExecutor, context: Context, timeout_s: float) -> bool:
    """One executor step; False when the context went away (an external shutdown).

    A shutdown from another thread can invalidate the context under a waiting or running
    callback (ExternalShutdownException, RCLError): that is a way to stop, not a failure.
    """
    try:
        executor.spin_once(timeout_sec=timeout_s)
    except Exception:  # noqa: BLE001 - only a shutdown race is expected here
        if rclpy.ok(context=context):
            raise
        return False
    return True


def spin_until_stopped(node: Node) -> None:
    """``rclpy.spin`` that ends on :data:`STOP` too (the waits are bounded, so it notices)."""
    executor = SingleThreadedExecutor(context=node.context)
    executor.add_node(node)
    try:
        while running(node.context) and spin_once(executor, node.context, SPIN_STEP_S):
            pass
    finally:
        executor.remove_node(node)
        executor.shutdown(timeout_sec=0)


def say(line: str, stream: TextIO | None = None, *, timeout_s: float = 1.0) -> bool:
    """Write one line to stdout (or ``stream``), giving up after ``timeout_s`` on a full pipe.

    ``ros2 launch`` and test harnesses read a node's output through pipes; a parent that
    stopped reading leaves a full pipe, and a plain ``print`` then blocks forever (retried
    through every signal).  A pipe is written through its own non-blocking open file
    description (``/proc/self/fd/N``), so the node's blocking descriptor, shared with other
    processes, is left as it is.  Returns whether the whole line went out.
    """
    stream = sys.stdout if stream is None else stream
    try:
        fd = stream.fileno()
        fifo = stat.S_ISFIFO(os.fstat(fd).st_mode)
    except (AttributeError, OSError, ValueError):  # no real descriptor (captured by pytest)
        print(line, file=stream, flush=True)
        return True
    data = (line + '\n').encode('utf-8', 'replace')
    if not fifo:
        try:
            stream.flush()
            os.write(fd, data)
            return True
        except OSError:
            return False
    try:
        out = os.open(f'/proc/self/fd/{fd}', os.O_WRONLY | os.O_NONBLOCK)
    except OSError:  # no reader left, or no /proc
        return False
    deadline = time.monotonic() + timeout_s
    try:
        while data:
            try:
                data = data[os.write(out, data):]
            except BlockingIOError:
                if time.monotonic() >= deadline:
                    return False
                time.sleep(0.01)
            except OSError:  # EPIPE: the reader is gone
                return False
        return True
    finally:
        os.close(out)


def cli_args(argv: Sequence[str] | None = None) -> list[str]:
    """Program arguments without ``--ros-args ...`` and without the program name."""
    args = list(sys.argv if argv is None else argv)
    return remove_ros_args(args=args)[1:]


def parse_cli(parser: argparse.ArgumentParser, argv: Sequence[str] | None) -> argparse.Namespace:
    return parser.parse_args(cli_args(argv))


def coerce_parameter(name: str, value: Any, want: type) -> Any:
    """A ROS parameter value as the config field's type, or ParameterError naming it.

    Parameters are declared with dynamic typing (so ``-p rate:=1`` and ``rate:=1.0`` both work);
    this is the one place that decides which values fit a field.
    """
    if want is bool and isinstance(value, bool):
        return value
    if want is float and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if want is int and isinstance(value, int) and not isinstance(value, bool):
        return value
    if want is str and isinstance(value, str):
        return value
    raise ParameterError(f'parameter {name}: {value!r} is not a {want.__name__}')


def fail(prog: str, message: object) -> int:
    say(f'{prog}: error: {message}', sys.stderr)
    return 1


def run_node(make_node: Callable[[list[str]], Node], argv: Sequence[str] | None = None,
             *, prog: str | None = None) -> int:
    """Run a node built by ``make_node(cli_args)``; returns the process exit code.

    A stop requested while the node is still being built is honoured as soon as it runs (a
    recorder then closes an empty but complete bag).  With ``argv=None`` (the process's own
    command line: it exits next), SIGINT/SIGTERM are ignored once the node is done: the
    interpreter's finalisation resets Python's handlers to the default, and launch's SIGTERM
    landing there killed an already finished node (exit -15).
    """
    args = list(sys.argv if argv is None else argv)
    prog = prog or os.path.basename(args[0] if args else 'node')
    STOP.clear()  # a request left by an earlier node in this process (tests) is not ours
    installed = STOP.install()
    STOP.watch_parent()
    use_package_profile()  # before the first DDS participant of the process
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Node | None = None
    code = 0
    try:
        node = make_node(remove_ros_args(args=args)[1:])
        run = getattr(node, 'run', None)
        if callable(run):
            code = int(run() or 0)
        else:
            spin_until_stopped(node)
    except KeyboardInterrupt:  # only where STOP could not be installed (not the main thread)
        code = 0
    except VslamWeatherError as err:
        code = fail(prog, err)
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        if installed and argv is None:
            STOP.ignore_from_now_on()
    return code
