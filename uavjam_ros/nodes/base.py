"""What every node shares: start-up settings and the parameter callbacks (check, then
apply), a counter of dropped messages, and the /diagnostics builder (statuses named
"<node>: <task>" as diagnostic_updater names them). rclpy and the message packages are
imported lazily."""
from __future__ import annotations

from typing import Any, Callable, Iterable

from ..errors import InputError
from . import convert
from .params import ParamSpec, Settings, declare_all, plain

OK, WARN, ERROR = 0, 1, 2


def declare_settings(node: Any, settings_cls: type, specs: Iterable[ParamSpec] | None = None,
                     extra: dict[str, Any] | None = None) -> Settings:
    """Declare the parameters (`specs`, default: the table of `settings_cls`) and return the
    checked start-up settings, `extra` values added (InputError: main() reports it)."""
    values = {k: plain(v) for k, v in declare_all(node, specs or settings_cls.SPECS).items()}
    return settings_cls.from_params({**(extra or {}), **values})


def set_result(why: str | None) -> Any:
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=why is None, reason=why or "")


def watch_parameters(node: Any, current: Callable[[], Settings],
                     apply: Callable[[Settings, set[str]], None],
                     check: Callable[[Settings], str | None] | None = None) -> None:
    """The one parameter style of every node (as ros2/demos): the on-set callback only checks
    a batch, each value and, with `check`, the settings it would give, and refuses it with the
    reason; the post-set callback applies it, `apply(new settings, names set)`."""
    def proposed(params: list[Any]) -> Settings:
        return current().replace({p.name: plain(p.value) for p in params})

    def on_set(params: list[Any]) -> Any:
        try:
            new = proposed(params)
            why = check(new) if check is not None else None
        except InputError as e:
            why = str(e)
        if why:
            node.get_logger().warning(f"rejected parameters: {why}")
        return set_result(why)

    def post_set(params: list[Any]) -> None:
        apply(proposed(params), {p.name for p in params})

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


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
