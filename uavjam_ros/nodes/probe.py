"""A listening node in a context of its own, spun on a background thread.

The demo uses it to print the live table and send action goals, and the integration tests to
watch topics, call services and actions and set parameters of node processes. Create it
with the domain id the nodes use; ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` must already
be in ``os.environ``.
"""
from __future__ import annotations

import contextlib
import threading
import time
from typing import Any, Callable, Iterator

from . import convert

DIAGNOSTICS_KEY = convert.DIAGNOSTICS_TOPIC
#: A service request without a response is sent again after this long (seconds).
RESEND_S = 5.0


class Probe:
    def __init__(self, domain_id: int, name: str = "uavjam_probe") -> None:
        import os

        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        if os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE") != "LOCALHOST":
            raise RuntimeError("set ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST before creating a "
                               "Probe")
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(domain_id),
                   signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.lock = threading.Lock()
        #: Held by each spin_once: an action client is made and destroyed outside of one
        #: (goals sent from several threads at once: a client destroyed mid-wait-set broke
        #: the executor, "action client pointer is invalid").
        self._spin_lock = threading.Lock()
        self._lock_wanted = 0
        self.messages: dict[str, list[Any]] = {}
        self._stop = False
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            if self._lock_wanted:
                time.sleep(0.002)  # let the thread that waits for _spin_lock have it
            try:
                with self._spin_lock:
                    self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                if self._stop:
                    break
                raise

    # ---- topics ---------------------------------------------------------------------------
    def listen(self, topic: str, msg_type: Any, qos: Any = None, key: str | None = None,
               callback: Callable[[Any], None] | None = None) -> str:
        key = key or topic
        with self.lock:
            self.messages.setdefault(key, [])

        def cb(msg: Any) -> None:
            with self.lock:
                self.messages[key].append(msg)
            if callback is not None:
                callback(msg)

        self.node.create_subscription(msg_type, topic, cb, qos if qos is not None else 100)
        return key

    def listen_defaults(self, namespace: str = "") -> None:
        """Every topic of the suite (of the stack in `namespace`), with its publisher's QoS;
        keyed by the relative name for the root namespace, else by the absolute name."""
        from diagnostic_msgs.msg import DiagnosticArray
        from geometry_msgs.msg import PoseStamped
        from nav_msgs.msg import OccupancyGrid, Path
        from uavjam_msgs.msg import Plan, SecrecyStatus, UavState
        from visualization_msgs.msg import MarkerArray

        latched = convert.latched_qos()
        for topic, typ, qos in ((convert.PLAN_TOPIC, Plan, latched),
                                (convert.PATH_TOPIC, Path, latched),
                                (convert.POSE_TOPIC, PoseStamped, 1000),
                                (convert.STATE_TOPIC, UavState, convert.state_qos()),
                                (convert.SECRECY_TOPIC, SecrecyStatus, convert.state_qos()),
                                (convert.MARKERS_TOPIC, MarkerArray, latched),
                                (convert.HEATMAP_TOPIC, OccupancyGrid, latched)):
            name = convert.topic_in(namespace, topic)
            self.listen(name, typ, qos, key=name if namespace else topic)
        if DIAGNOSTICS_KEY not in self.messages:
            self.listen(convert.DIAGNOSTICS_TOPIC, DiagnosticArray, 100)

    def got(self, key: str) -> list[Any]:
        with self.lock:
            return list(self.messages.get(key, []))

    def wait_for(self, pred: Callable[[], Any], timeout_s: float, what: str = "condition") -> Any:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            v = pred()
            if v:
                return v
            time.sleep(0.05)
        raise TimeoutError(f"timed out after {timeout_s:g} s waiting for {what}")

    # ---- services and parameters ----------------------------------------------------------
    def call(self, srv_type: Any, name: str, request: Any, timeout_s: float = 60.0) -> Any:
        """The service's response; the request is sent again every RESEND_S without one.

        Only for idempotent requests (parameters): a server drops its response when it has
        not yet discovered the client's response reader (Fast DDS waits 100 ms for it;
        ros2/rmw_fastrtps#467), and under load that wait is not enough."""
        with self._outside_spin():
            client = self.node.create_client(srv_type, name)
        try:
            if not client.wait_for_service(timeout_sec=timeout_s):
                raise TimeoutError(f"service {name} not available after {timeout_s:g} s")
            deadline = time.monotonic() + timeout_s
            futures = []
            while True:
                futures.append(client.call_async(request))
                end = min(deadline, time.monotonic() + RESEND_S)
                while time.monotonic() < end:
                    done = [f for f in futures if f.done()]
                    if done:
                        return done[0].result()
                    time.sleep(0.02)
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"service {name} gave no answer in {timeout_s:g} s "
                                       f"({len(futures)} requests)")
        finally:
            with self._outside_spin():
                self.node.destroy_client(client)

    # ---- actions ----------------------------------------------------------------------------
    def send_goal(self, action_type: Any, name: str, goal: Any, timeout_s: float = 120.0,
                  feedback: Callable[[Any], None] | None = None,
                  on_accept: Callable[[Any], None] | None = None) -> Any:
        """Send a goal, wait for its result (the action's Result message); `feedback` gets
        each feedback message, `on_accept` the goal handle (e.g. to cancel it)."""
        from rclpy.action import ActionClient

        with self._outside_spin():
            client = ActionClient(self.node, action_type, name)
        try:
            if not client.wait_for_server(timeout_sec=timeout_s):
                raise TimeoutError(f"action {name} not available after {timeout_s:g} s")
            cb = (lambda m: feedback(m.feedback)) if feedback is not None else None
            handle = self._wait(client.send_goal_async(goal, feedback_callback=cb), timeout_s,
                                f"action {name} gave no answer to the goal")
            if not handle.accepted:
                raise RuntimeError(f"action {name} rejected the goal")
            if on_accept is not None:
                on_accept(handle)
            return self._wait(handle.get_result_async(), timeout_s,
                              f"action {name} gave no result").result
        finally:
            with self._outside_spin():
                client.destroy()

    @contextlib.contextmanager
    def _outside_spin(self) -> Iterator[None]:
        """Between two spin_once calls (the executor is not walking the node's entities)."""
        with self.lock:
            self._lock_wanted += 1
        try:
            with self._spin_lock:
                yield
        finally:
            with self.lock:
                self._lock_wanted -= 1

    def replan(self, name: str = "/planner/replan", from_current: bool = False,
               timeout_s: float = 120.0, feedback: Callable[[Any], None] | None = None) -> Any:
        """The planner's ~/replan action: its Result (success, plan_id, message)."""
        from uavjam_msgs.action import Replan

        return self.send_goal(Replan, name, Replan.Goal(from_current=from_current), timeout_s,
                              feedback)

    @staticmethod
    def _wait(fut: Any, timeout_s: float, what: str) -> Any:
        deadline = time.monotonic() + timeout_s
        while not fut.done():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{what} in {timeout_s:g} s")
            time.sleep(0.02)
        return fut.result()

    def set_parameters(self, node_name: str, values: dict[str, Any], timeout_s: float = 30.0
                       ) -> list[Any]:
        """SetParametersResult per parameter (set one by one, as `ros2 param set` does)."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return list(self.call(SetParameters, f"/{node_name}/set_parameters", req,
                              timeout_s).results)

    def set_parameters_atomically(self, node_name: str, values: dict[str, Any],
                                  timeout_s: float = 30.0) -> Any:
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in values.items()]
        return self.call(SetParametersAtomically, f"/{node_name}/set_parameters_atomically", req,
                         timeout_s).result

    def get_parameters(self, node_name: str, names: list[str], timeout_s: float = 30.0) -> dict:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        req = GetParameters.Request(names=names)
        res = self.call(GetParameters, f"/{node_name}/get_parameters", req, timeout_s)
        return {n: parameter_value_to_python(v) for n, v in zip(names, res.values)}

    def close(self) -> None:
        import rclpy

        self._stop = True
        self._thread.join(timeout=5.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        finally:
            rclpy.try_shutdown(context=self.context)

    def __enter__(self) -> "Probe":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
