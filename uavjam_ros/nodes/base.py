"""What every node shares: start-up and on-set-parameters validation, a counter of dropped
messages, and the /diagnostics builder (statuses named "<node>: <task>" as
diagnostic_updater names them). rclpy and the message packages are imported lazily."""
from __future__ import annotations

from typing import Any, Callable, Iterable

from . import convert
from .params import ParamSpec, by_name, check_value, declare_all, plain

OK, WARN, ERROR = 0, 1, 2


def declare_checked(node: Any, specs: Iterable[ParamSpec]) -> dict[str, Any]:
    """Declare every parameter and check its start-up value (ValueError: main() reports it)."""
    specs = list(specs)
    values = {k: plain(v) for k, v in declare_all(node, specs).items()}
    for s in specs:
        why = check_value(s, values[s.name])
        if why:
            raise ValueError(why)
    return values


def check_params(params: Iterable[Any], specs: dict[str, ParamSpec]) -> str | None:
    """The reason a batch of rclpy Parameters is refused, or None."""
    for p in params:
        spec = specs.get(p.name)
        why = check_value(spec, plain(p.value)) if spec is not None else None
        if why:
            return why
    return None


def set_result(why: str | None) -> Any:
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=why is None, reason=why or "")


def param_callback(node: Any, specs: list[ParamSpec],
                   apply: Callable[[list[Any]], str | None] | None = None) -> None:
    """Register the on-set-parameters callback: checks every value, then `apply` (which may
    refuse the batch by returning a reason)."""
    table = by_name(specs)

    def cb(params: list[Any]) -> Any:
        why = check_params(params, table)
        if why is None and apply is not None:
            why = apply(params)
        if why:
            node.get_logger().warning(f"rejected parameters: {why}")
        return set_result(why)

    node.add_on_set_parameters_callback(cb)


class Rejects:
    """Messages dropped by validation: one warning line each, counted for /diagnostics."""

    def __init__(self, warn: Callable[[str], None]) -> None:
        self.warn = warn
        self.count = 0
        self.by_topic: dict[str, int] = {}
        self.last = ""
        self._reported = 0

    def drop(self, topic: str, err: Exception) -> None:
        self.count += 1
        self.by_topic[topic] = self.by_topic.get(topic, 0) + 1
        self.last = f"{topic}: {err}"
        self.warn(f"dropped a message on {topic}: {err}")

    def take(self, topic: str, decode: Callable[[Any], Any], msg: Any) -> Any:
        """decode(msg), or None (dropped and counted) on a MessageError."""
        try:
            return decode(msg)
        except convert.MessageError as e:
            self.drop(topic, e)
            return None

    def values(self) -> dict[str, str]:
        kv = {convert.Diag.REJECTED: str(self.count)}
        if self.last:
            kv[convert.Diag.LAST_REJECTED] = self.last
        return kv

    def new_since_report(self) -> bool:
        new, self._reported = self.count > self._reported, self.count
        return new


class Diagnostics:
    """Publishes one DiagnosticStatus "<node>: <task>" with the node's rejects added."""

    def __init__(self, node: Any, task: str, hardware_id: str, rejects: Rejects) -> None:
        from diagnostic_msgs.msg import DiagnosticArray

        self.node, self.task, self.hardware_id, self.rejects = node, task, hardware_id, rejects
        self.pub = node.create_publisher(DiagnosticArray, convert.DIAGNOSTICS_TOPIC, 10)

    def publish(self, level: int, message: str, kv: dict[str, Any]) -> None:
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

        kv = {**{k: str(v) for k, v in kv.items()}, **self.rejects.values()}
        if self.rejects.new_since_report():
            level = max(level, WARN)
            message = f"{message}; dropped {self.rejects.last}"
        st = DiagnosticStatus(level=bytes([level]), message=message[:500],
                              name=convert.diagnostic_name(self.node.get_name(), self.task),
                              hardware_id=self.hardware_id,
                              values=[KeyValue(key=k, value=v) for k, v in kv.items()])
        arr = DiagnosticArray()
        arr.header.stamp = self.node.get_clock().now().to_msg()
        arr.status = [st]
        try:
            self.pub.publish(arr)
        except Exception:  # noqa: BLE001 - publisher gone at shutdown
            pass
