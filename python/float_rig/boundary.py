"""A driver's side of the hardware boundary, on the official iceoryx2 Python binding.

`Boundary(rig_path)` joins the rig's iceoryx2 domain as the rig file says (its
`iceoryx2` config file, or the `iceoryx2.toml` beside it, and its `domain`), opens the
four boundary services with the rig's settings, and does what the rig expects of a
driver: every publish followed by a notify on `<service>.ready`, the frames of tick k
stamped with k (the encoder frame first, then the PSD frame), the commands of tick k
taken by their stamp.
"""

import os
import time
import tomllib

import iceoryx2 as iox2

from .wire import (
    HISTORY,
    HW_ENCODERS,
    HW_PSD,
    HW_SERVOS,
    HW_VALVES,
    SUBSCRIBER_BUFFER,
    EncoderFrame,
    PsdFrame,
    ServoCommand,
    ValveCommand,
    ready,
)

# The rig's own limits when no iceoryx2 config file is found (the values of its shipped
# `config/iceoryx2.toml`).
_LIMITS = {
    "publish_subscribe": {"max_publishers": 4, "max_subscribers": 16, "max_nodes": 24},
    "event": {"max_listeners": 16, "max_notifiers": 16, "max_nodes": 36},
}


def domain_config(rig_path):
    """The iceoryx2 config of the rig file at `rig_path`: its `iceoryx2` file (relative
    to the rig file), else the `iceoryx2.toml` beside it, else the rig's own limits in
    the domain `float_`; its `domain`, when given, as the prefix."""
    with open(rig_path, "rb") as f:
        rig = tomllib.load(f)
    here = os.path.dirname(os.path.abspath(rig_path))
    named = rig.get("iceoryx2")
    path = os.path.join(here, named) if named else os.path.join(here, "iceoryx2.toml")
    if named or os.path.isfile(path):
        cfg = iox2.config.from_file(iox2.FilePath.new(path))
    else:
        cfg = iox2.config.default()
        cfg.global_cfg.prefix = iox2.FileName.new("float_")
        for section, values in _LIMITS.items():
            s = getattr(cfg.defaults, section)
            for k, v in values.items():
                setattr(s, k, v)
    if rig.get("domain"):
        cfg.global_cfg.prefix = iox2.FileName.new(rig["domain"])
    return cfg


class Boundary:
    """The driver's ports: publishers of the encoder and PSD frames, subscribers of the
    valve and servo commands."""

    def __init__(self, rig_path, node_name="driver"):
        self.node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(node_name))
            .config(domain_config(rig_path))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        self._encoders = self._publisher(HW_ENCODERS, EncoderFrame)
        self._psd = self._publisher(HW_PSD, PsdFrame)
        self._valves = self._subscriber(HW_VALVES, ValveCommand)
        self._servos = self._subscriber(HW_SERVOS, ServoCommand)
        ev = self._event(HW_VALVES)
        self._valves_ready = ev.listener_builder().create()
        self._pending_valves = {}
        self._pending_servos = {}

    def _event(self, service):
        return (
            self.node.service_builder(iox2.ServiceName.new(ready(service)))
            .event()
            .open_or_create()
        )

    def _data(self, service, t):
        return (
            self.node.service_builder(iox2.ServiceName.new(service))
            .publish_subscribe(t)
            .history_size(HISTORY)
            .subscriber_max_buffer_size(SUBSCRIBER_BUFFER)
            .enable_safe_overflow(True)
            .open_or_create()
        )

    def _publisher(self, service, t):
        return (
            self._data(service, t).publisher_builder().create(),
            self._event(service).notifier_builder().create(),
        )

    def _subscriber(self, service, t):
        return self._data(service, t).subscriber_builder().create()

    @staticmethod
    def _send(port, frame):
        publisher, notifier = port
        frame.stamp.sent_ns = time.monotonic_ns()
        publisher.send_copy(frame)
        notifier.notify()

    def publish_frames(self, encoders: EncoderFrame, psd: PsdFrame):
        """Publishes one tick's frames as the rig expects: the encoder frame first (it
        wakes the actuator), then the PSD frame, each with its notify."""
        self._send(self._encoders, encoders)
        self._send(self._psd, psd)

    def _drain(self, sub, into):
        while True:
            s = sub.receive()
            if s is None:
                return
            v = type(s.payload().contents).from_buffer_copy(s.payload().contents)
            # Give the sample back at once: a subscriber may borrow only a few.
            s.delete()
            into[v.stamp.tick] = v

    def commands_of(self, tick, timeout_s, cancel=lambda: False):
        """The valve and servo commands of `tick`, each `None` if it did not come within
        `timeout_s` or `cancel()` turned true (commands of other ticks are set aside)."""
        deadline = time.monotonic() + timeout_s
        while True:
            self._drain(self._servos, self._pending_servos)
            self._drain(self._valves, self._pending_valves)
            v, s = self._pending_valves.get(tick), self._pending_servos.get(tick)
            left = deadline - time.monotonic()
            if (v is not None and s is not None) or left <= 0 or cancel():
                for d in (self._pending_valves, self._pending_servos):
                    for k in [k for k in d if k <= tick]:
                        del d[k]
                return v, s
            self._valves_ready.timed_wait(iox2.Duration.from_secs_f64(min(left, 0.05)))
