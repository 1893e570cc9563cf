"""Rules the launch files share; each loads this file by path (launch files are no package).

``ros2 launch`` ends only when every process has ended, or on a ``Shutdown`` event.  A CI job
therefore needs one rule: when a given process exits, shut the whole launch down (after a
settle time for the consumers), so the others are stopped with SIGINT, finish their files and
``ros2 launch`` returns.  It serves two cases: a finite source (player, sim with a finite
sequence) is done, and a required process (the recorder) died, e.g. of a bad ``out:=``, which
would otherwise leave the source waiting for its subscriber forever.
"""

from launch.actions import EmitEvent, RegisterEventHandler, TimerAction
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown


class ProcessFailed(RuntimeError):
    """A process the launch depends on exited with an error: ``ros2 launch`` returns 1."""


def shutdown_after_exit(process, reason, settle_s='0.0', condition=None):  # noqa: ANN001,ANN201
    """A handler: ``settle_s`` after ``process`` exits cleanly, Shutdown; on a failure, at once.

    A failed exit (non-zero code) raises :class:`ProcessFailed` in the handler: ``launch``
    then logs "Caught exception in launch ...: <name> exited with code N", shuts everything
    down and returns 1 (a process's own exit code never reaches ``ros2 launch``'s).  Nothing
    happens when the launch is shutting down already (Ctrl-C, or another rule fired first):
    the settle time would only delay the end.
    """
    settle_then_shut_down = TimerAction(
        period=settle_s, actions=[EmitEvent(event=Shutdown(reason=reason))])

    def on_exit(event, context):  # noqa: ANN001,ANN202
        if context.is_shutdown:
            return None
        if event.returncode:
            raise ProcessFailed(f'{event.action.name} exited with code {event.returncode} '
                                f'({reason})')
        return [settle_then_shut_down]

    return RegisterEventHandler(OnProcessExit(target_action=process, on_exit=on_exit),
                                condition=condition)
