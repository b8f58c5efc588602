"""primitive_segmenter: wrench + controller state in, closed primitives and checkpoints out."""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import String

from rcbht_monitor.nodes.cdr import CdrError, wrench_from_cdr
from rcbht_monitor.nodes.inputs import Deduplicate, Inputs, close_input_node, take_message
from rcbht_monitor.nodes.lifecycle import Steps, run_node
from rcbht_monitor.nodes.parameters import (
    PRIORITY,
    Param,
    declare,
    executor_param,
    values,
    watch,
    wrench_params,
)
from rcbht_monitor.nodes.qos import latched, reliable, wrench_qos
from rcbht_monitor.nodes.spinning import events_executor
from rcbht_monitor.nodes.task_params import input_topic, node_task
from rcbht_monitor.nodes.topics import TOPICS, to_json
from rcbht_monitor.online.segmenter import STORM_STARTS, STORM_WINDOW, SegmenterCore
from rcbht_monitor.online.validation import MAX_TRIAL_NAME, state_name, trial_name
from rcbht_monitor.taxonomy import load_config

PARAMS = (
    Param("task", "", "task file (states, sample period, thresholds, topics; \"\" = the "
          "shipped hiro_snap)"),
    Param("profile", "", "threshold profile of the task (\"\" = its default_profile; "
          "hiro_snap: online)"),
    *wrench_params("while busy"),
    Param("reorder_samples", 4, "samples held back so a late state message still lands "
          "exactly (4 ms at 1 kHz; each is encoded on the way of a state verdict)", low=0),
    Param("wrench_timeout", 1.0, "s (wall) without a wrench sample that end the running "
          "trial", runtime="applied at the next tick (also to the running trial)", low=0.001),
    Param("end_hold", 0.05, "s without a later sample before an announcement (e.g. end) is "
          "applied; a sample published before an end that comes later still is dropped "
          "(logged)", low=0.0),
    Param("eval_period", 0.1, "s of message time between anytime evaluations (rcbht/prefix); "
          "0 = none; must be the anytime model's", low=0.0),
    Param("startup_hold", 4.0, "s after start that samples wait (unencoded) for the latched "
          "state history (Fast DDS sends it to a late joiner after a heartbeat: up to 3 s)",
          low=0.0),
    executor_param("events: a timer polls the inputs (node <name>_input) | single: callbacks"),
    Param("poll_period", 0.005, "s between polls of the inputs (events; a state wakes one at "
          "once)", runtime="applied at once", low=0.0001),
    Param("await_sample", 0.01, "s a poll waits for the first sample after a state message "
          "(applies it at once; events executor)", runtime="applied at once", low=0.0,
          high=1.0),
    *PRIORITY,
)


class PrimitiveSegmenter(Steps, Node):
    """The segmenter (managed: ``managed(PrimitiveSegmenter)``, nodes/lifecycle.py)."""

    def __init__(self, **kwargs) -> None:
        super().__init__("primitive_segmenter", **kwargs)
        declare(self, PARAMS)
        # composers hosted in this process take each message directly (see all_in_one)
        self.local_composers: list[Callable[[dict], None]] = []
        self.inputs: Node | None = None
        self.poll_timer = None
        self.core = None  # built at activate
        self.checks: Inputs | None = None
        watch(self, PARAMS, {"wrench_timeout": self.set_timeout,
                             "poll_period": self.set_poll_period,
                             "await_sample": self.set_await_sample})
        self.bring_up()

    def setup(self) -> None:
        """(configure) The task and its threshold profile."""
        p = values(self, PARAMS)
        self.task = node_task(self)
        self.config = load_config(p["profile"] or None, self.task)

    def forget(self) -> None:
        self.config = self.core = None

    def start(self) -> None:
        """(activate) A fresh core (what was latched before now is history), the outputs,
        the input subscriptions (polled from an input node under the events executor) and
        the timers."""
        p = values(self, PARAMS)
        task = self.task
        self.timeout = float(p["wrench_timeout"])
        self.started_ns = time.time_ns()  # state/trial messages published before: history
        self.core = SegmenterCore(self.config, int(p["reorder_samples"]),
                                  float(p["end_hold"]), float(p["eval_period"]),
                                  float(p["startup_hold"]), self.started_ns)
        self.out = self.create_publisher(String, TOPICS["primitives"], reliable())
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPICS["diagnostics"], 10)
        self.reported_states: set[str] = set()
        self.pub_runs = self.create_publisher(String, TOPICS["runs"], latched(10))
        self.checks = Inputs(self)
        guard = self.checks.guard
        steady = Clock(clock_type=ClockType.STEADY_TIME)  # runs when /clock has stopped too
        # polled inputs only where the events executor runs (on the single-threaded one a
        # 1 ms timer would cost more than the callbacks)
        polled = p["executor"] == "events" and events_executor() is not None
        self.inputs = self._input_node() if polled else None
        owner = self.inputs or self
        # announcements first: a poll takes them before the samples published after them. The
        # state topic twice: latched (the history a late joiner needs) and volatile (matches a
        # controller publishing with default QoS); a message both get is taken once
        state, wrench = input_topic(task, "state"), input_topic(task, "wrench")
        self.topics = {"wrench": wrench, "state": state}
        self.seen_state = Deduplicate()
        sub = self.checks.subscribe
        subs = [sub(String, TOPICS["trial"], self.on_trial, latched(1), owner),
                # a volatile publisher matches the second one
                sub(String, state, self.on_state, latched(10), owner, expected=("DURABILITY",)),
                sub(String, state, self.on_state, reliable(100), owner),
                # raw: the samples are read from their bytes (nodes/cdr.py), no message objects
                sub(WrenchStamped, wrench, self.on_wrench,
                    wrench_qos(p["wrench_qos"], int(p["wrench_depth"])), owner, raw=True)]
        self.polled = subs
        self.batch = max(1, int(p["reorder_samples"]) // 2)
        self.await_sample = float(p["await_sample"])
        self.poll_timer = None
        if self.inputs is not None:
            self.poll_timer = self.create_timer(float(p["poll_period"]), guard("poll", self.poll),
                                                clock=steady)
            # an announcement wakes a poll at once (its copy here carries no info, the
            # poll takes the input node's): a state does not wait for the next period
            for topic, qos in ((TOPICS["trial"], latched(1)), (state, latched(10)),
                               (state, reliable(100))):
                self.create_subscription(String, topic, guard(topic, self.wake), qos)
        else:  # the trial-end hold and the wrench timeout run even with a stopped /clock,
            # after the waiting messages are taken (as a poll does): a stalled executor does
            # not end a trial ahead of the samples still queued for it
            self.create_timer(0.02, guard("tick", self.take_then_tick), clock=steady)

    def set_timeout(self, value: float) -> None:
        self.timeout = float(value)  # (read again at activate)

    def set_poll_period(self, value: float) -> None:
        if self.poll_timer is not None:  # (executor single: no poll, nothing to change)
            self.poll_timer.timer_period_ns = round(float(value) * 1e9)
            self.poll_timer.reset()

    def set_await_sample(self, value: float) -> None:
        self.await_sample = float(value)

    def _input_node(self) -> Node:
        """The node that owns the input subscriptions when they are polled. Jazzy's events
        executor passes no message info to callbacks, and the segmenter orders wrench and
        state messages by their DDS source timestamps; so no executor spins this node, and
        :meth:`poll` takes its messages with their info (docs/internals.md)."""
        return Node(f"{self.get_name()}_input", namespace=self.get_namespace(),
                    context=self.context, start_parameter_services=False)

    def poll(self) -> None:
        """Take every message waiting on the input subscriptions: the announcements, then at
        most ``batch`` samples, again until no sample waits. An announcement that arrives
        while a backlog of samples is taken is so overtaken by at most ``batch`` of them,
        fewer than ``reorder_samples`` (it still lands exactly)."""
        self.take_waiting()
        self.await_next_sample(self.polled[-1])
        self.on_tick()

    def take_waiting(self) -> None:
        """The announcements, then at most ``batch`` samples, again until no sample waits."""
        *announcements, wrench = self.polled
        while True:
            for sub in announcements:
                while take_message(sub):
                    pass
            if not all(take_message(wrench) for _ in range(self.batch)):
                break

    def take_then_tick(self) -> None:
        """(``executor: single``) The tick, once the messages already waiting are taken."""
        self.take_waiting()
        self.on_tick()

    def wake(self, _msg: String) -> None:
        self.poll()

    def await_next_sample(self, wrench) -> None:
        """A state message applies at the first sample published after it, which may come
        just after this poll: take it as it arrives (0.1 ms naps, up to ``await_sample`` s
        after the state came) instead of a poll period later. Costs nothing between states."""
        since = self.core.awaiting_since()
        if since is None:
            return
        deadline = since + self.await_sample
        while self.core.awaiting_since() == since and time.monotonic() < deadline:
            if not take_message(wrench):
                time.sleep(0.0001)

    def send(self, msgs: list[dict]) -> None:
        for hand_over in self.local_composers:  # all before the topic: a checkpoint's
            for m in msgs:  # verdict does not wait for the primitives published before it
                hand_over(m)
        for m in msgs:
            if m["kind"] == "trial_start":  # the announcement the composers and monitor check
                self.pub_runs.publish(to_json(m))
            self.out.publish(to_json(m))

    def on_wrench(self, data: bytes, info) -> None:
        try:
            stamp, values = wrench_from_cdr(data)
        except CdrError as exc:
            self.checks.reject(self.topics["wrench"], "not-a-wrench", str(exc))
            return
        self.send(self.core.wrench(stamp, values, int(info.get("source_timestamp", 0)),
                                   info.get("publication_sequence_number")))

    def on_state(self, msg: String, info) -> None:
        if not self.seen_state.first(msg.data, info):
            return  # the same message, from the other subscription
        name = state_name(msg.data)  # a longer one is rejected
        self.send(self.core.state(name, int(info.get("source_timestamp", 0)),
                                  info.get("publication_sequence_number")))

    def on_trial(self, msg: String, info) -> None:
        name, cut = trial_name(msg.data)
        if cut:
            self.checks.reject(TOPICS["trial"], "name-cut",
                              f"a trial name over {MAX_TRIAL_NAME} characters: cut")
        self.send(self.core.set_trial_name(name, int(info.get("source_timestamp", 0))))

    def on_tick(self) -> None:
        self.send(self.core.tick(self.timeout))
        if len(self.core.unknown_states) > len(self.reported_states):
            self.report_unknown_states()
        for what, n in self.core.news():
            self.report(what, n)

    def report(self, what: str, n: int) -> None:
        """Say what the core counted anew (``n`` more of ``what``, :meth:`SegmenterCore.news`)."""
        core = self.core
        if what == "after_end":
            self.get_logger().warning(f"{n} sample(s) published before an end message came "
                                      "more than end_hold after it was applied: dropped")
        elif what.startswith("second_writer:"):
            topic = self.topics[what.split(":")[1]]
            self.checks.reject(topic, "second-writer", f"{n} message(s) of a second writer on "
                               "the topic: not taken into the running trial", n)
        elif what == "sparse_trials":
            self.checks.note("sparse-samples", "wrench samples sparser than the task's period "
                             f"({self.task.sample_period * 1e3:g} ms; {core.sparse_trials} "
                             "trial(s) so far): verdicts WARN `sparse-samples`, no alarm; use a "
                             "task (and model) whose sample_period matches the sensor")
        elif what == "stale_history":
            self.checks.note("stale-history", "latched controller_state / rcbht/trial messages "
                             "from before this node started came after live ones: ignored")
        elif what == "storms":
            self.checks.note("trial-storm", f"storm of trial starts (> {STORM_STARTS} in "
                             f"{STORM_WINDOW:g} s; {core.storms} so far): the too-short "
                             "trials that end during it get no verdicts")

    def report_unknown_states(self) -> None:
        """Once per name: a state message outside the task, as an error on the log and on
        /diagnostics (the trial's later verdicts carry ``unknown-state``, incomplete)."""
        new = [n for n in self.core.unknown_states if n not in self.reported_states]
        self.reported_states.update(new)
        task = self.task
        text = (f"state message(s) {', '.join(repr(n[:64]) for n in new)} not in task "
                f"{task.name!r} (states {list(task.states)}, end states "
                f"{list(task.end_states)}): ignored, the trial's verdicts are incomplete; "
                "set the segmenter's 'task' parameter to the controller's task file")
        self.get_logger().error(text)
        values = [KeyValue(key=n[:64], value=str(c)) for n, c in self.core.unknown_states.items()]
        status = DiagnosticStatus(level=DiagnosticStatus.ERROR, name="rcbht: controller states",
                                  message=text, hardware_id=self.get_fully_qualified_name(),
                                  values=values)
        diag = DiagnosticArray(status=[status])
        diag.header.stamp = self.get_clock().now().to_msg()
        self.pub_diag.publish(diag)

    def finish(self, why: str) -> None:
        """End the running trial (its last checkpoints flagged ``interrupted:<why>``)."""
        if self.core is not None:
            self.send(self.core.end(why))

    def close_inputs(self) -> None:
        """Hand the borrowed event handlers back, then destroy the input node."""
        self.inputs = close_input_node(self.checks, self.inputs)
        self.poll_timer = None


def main(args: list[str] | None = None) -> int:
    """``primitive_segmenter [--managed]`` (``--managed``: a lifecycle node)."""
    return run_node(PrimitiveSegmenter, args)


if __name__ == "__main__":
    sys.exit(main())
