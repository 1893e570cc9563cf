"""A subscriber node in the test process that records what arrives over real DDS.

Spun on a background thread, so the test's main thread runs the node under test as a
subprocess and waits on :meth:`Probe.wait` with a predicate over what has come.
"""

from __future__ import annotations

from contextlib import contextmanager
import threading
import time
from typing import Any, Callable, Iterator

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_srvs.srv import Trigger


class Probe:
    """A subscriber node spun on a background thread; records (arrival time, message)."""

    def __init__(self, topics: dict[str, type], *, best_effort: bool = False) -> None:
        self.node = Node('dds_probe')
        self.got: dict[str, list[tuple[float, Any]]] = {t: [] for t in topics}
        self._cond = threading.Condition()
        profile = QoSProfile(depth=200, reliability=ReliabilityPolicy.BEST_EFFORT
                             if best_effort else ReliabilityPolicy.RELIABLE)
        for topic, cls in topics.items():
            self.node.create_subscription(cls, topic, self._callback(topic), profile)
        self._executor = SingleThreadedExecutor()
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _callback(self, topic: str) -> Callable[[Any], None]:
        def on_msg(msg: Any) -> None:
            with self._cond:
                self.got[topic].append((time.monotonic(), msg))
                self._cond.notify_all()
        return on_msg

    def msgs(self, topic: str) -> list[Any]:
        with self._cond:
            return [m for _, m in self.got[topic]]

    def wait(self, predicate: Callable[[], bool], timeout: float = 20.0) -> bool:
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate():
                left = deadline - time.monotonic()
                if left <= 0:
                    return False
                self._cond.wait(left)
        return True

    def count(self, topic: str) -> int:
        with self._cond:
            return len(self.got[topic])

    def call(self, service: str, timeout: float = 10.0) -> Trigger.Response:
        client = self.node.create_client(Trigger, service)
        try:
            assert client.wait_for_service(timeout_sec=timeout), f'{service} never appeared'
            future = client.call_async(Trigger.Request())
            done = threading.Event()
            future.add_done_callback(lambda _f: done.set())
            assert done.wait(timeout), f'{service} did not answer'
            return future.result()
        finally:
            self.node.destroy_client(client)

    def close(self) -> None:
        self._executor.shutdown(timeout_sec=1.0)
        self._thread.join(timeout=2.0)
        self.node.destroy_node()


@contextmanager
def probe(topics: dict[str, type], **kw: Any) -> Iterator[Probe]:
    p = Probe(topics, **kw)
    try:
        yield p
    finally:
        p.close()
