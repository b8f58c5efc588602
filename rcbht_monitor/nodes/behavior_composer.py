"""behavior_composer: closed primitives in; MCs/LLBs as they change and state summaries out.

The same class runs as ``anytime_composer`` (console script of its own): it answers the
segmenter's prefix messages with the anytime features on ``rcbht/prefix`` instead. Rebuilding
every layer of the trial so far at each anytime evaluation (every 0.1 s of message time) costs
more than all state summaries together and grows with the trial, so it runs in a process of its
own and never delays a state's verdict.

``rcbht/composites`` and ``rcbht/behaviors`` (every ``publish_period``, only while someone
subscribes): the behavior_composer recomputes the layers of the closed primitives of one axis
per tick, which delays a state summary that arrives meanwhile by up to one such rebuild; the
anytime_composer, given a ``publish_period``, publishes the layers of its latest prefix
encoding instead, at no extra cost. For the lowest state latency with the layers published,
set ``publish_period`` 0 on the behavior_composer and 0.2 on the anytime_composer.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import asdict

from rclpy.node import Node
from std_msgs.msg import String

from rcbht_monitor.io.serialize import behavior_dict
from rcbht_monitor.online.composer import ComposerCore
from rcbht_monitor.online.validation import (
    Runs,
    run_announcement,
    segmenter_message,
    state_name,
)
from rcbht_monitor.taxonomy import load_config

from .inputs import Inputs
from .lifecycle import Steps, run_node
from .parameters import PRIORITY, Param, declare, executor_param, values, variant, watch
from .qos import latched, reliable
from .task_params import input_topic, node_task
from .topics import TOPICS, to_json

PARAMS = (
    Param("task", "", "task file (\"\" = the shipped hiro_snap); must be the segmenter's"),
    Param("profile", "", "threshold profile (\"\" = the task's default); must be the "
          "segmenter's"),
    Param("publish_period", 0.2, "s between updates of one axis on rcbht/composites and "
          "rcbht/behaviors (0: none); computed only while someone subscribes, and then it "
          "delays state summaries (one axis's rebuild per tick): set 0 here and 0.2 on the "
          "anytime_composer", runtime="applied at once", low=0.0),
    Param("state_summaries", True, "answer checkpoints with rcbht/state_summary"),
    Param("anytime_features", False, "answer prefix messages with rcbht/prefix (the "
          "anytime_composer's job)"),
    executor_param(),
    *PRIORITY,
)
# the anytime work yields the CPU to the state path: a state's verdict never waits for it
ANYTIME_PARAMS = variant(PARAMS, {
    "publish_period": (0.0, "> 0: publish rcbht/composites, rcbht/behaviors from each prefix "
                       "encoding (every axis, at most this often; no extra cost; open segments "
                       "included)"),
    "state_summaries": (False, "the behavior_composer answers checkpoints"),
    "anytime_features": (True, "answer prefix messages with rcbht/prefix (features for "
                         "rcbht/p_failure)"),
    "nice": (10, "lower CPU priority: on a busy machine the state verdicts go first"),
})


class BehaviorComposer(Steps, Node):
    """The composer (managed: ``managed(BehaviorComposer)``, nodes/lifecycle.py)."""

    def __init__(self, name: str = "behavior_composer", params: tuple[Param, ...] = PARAMS,
                 **kwargs) -> None:
        super().__init__(name, **kwargs)
        self.params = params
        p = declare(self, params)
        self.summaries, self.prefixes = bool(p["state_summaries"]), bool(p["anytime_features"])
        # failure monitors hosted in this process take each state summary directly
        self.local_monitors: list[Callable[[dict], None]] = []
        self.fed_directly = False  # a segmenter in this process hands its messages over
        self.layer_timer = None
        self.core: ComposerCore | None = None  # built at activate
        self.sub_primitives = None
        self.period = float(p["publish_period"])
        self.take_local = self.handed_over
        self.handed = 0  # segmenter messages handed over in-process (see all_in_one)
        watch(self, params, {"publish_period": self.set_period})
        self.bring_up()

    def setup(self) -> None:
        """(configure) The task and its threshold profile."""
        p = values(self, self.params)
        self.config = load_config(p["profile"] or None, node_task(self))

    def forget(self) -> None:
        self.config = self.core = None

    def start(self) -> None:
        """(activate) A fresh core (a trial running now is one it joins mid-way), the
        outputs, the inputs, the layer timer."""
        self.core = ComposerCore(self.config, runs=Runs())
        self.checks = Inputs(self)
        guard = self.checks.guard
        self.dirty: set[str] = set()
        self.state = ""
        self.pub_mc = self.create_publisher(String, TOPICS["composites"], reliable(100))
        self.pub_llb = self.create_publisher(String, TOPICS["behaviors"], reliable(100))
        self.pub_sum = self.create_publisher(String, TOPICS["summary"], latched(20))
        self.pub_prefix = self.create_publisher(String, TOPICS["prefix"], reliable())
        self.checks.subscribe(String, TOPICS["runs"], self.on_run, latched(10))
        self.sub_primitives = None if self.fed_directly else self.checks.subscribe(
            String, TOPICS["primitives"], self.on_primitive, reliable())
        self.take_local = guard(TOPICS["primitives"], self.handed_over)
        state = input_topic(self.config.task, "state")  # volatile: publishers of any durability
        self.checks.subscribe(String, state, self.on_state, reliable(10))
        self.published_at = 0.0
        self.layer_timer = None
        self.set_period(self.period)

    def close_inputs(self) -> None:
        self.layer_timer = None  # (destroyed with the rest)

    def feed_directly(self) -> None:
        """A segmenter in this process hands its messages over (``take_local``): no copy
        from the topic."""
        self.fed_directly = True
        if self.sub_primitives is not None:
            self.destroy_subscription(self.sub_primitives)
            self.sub_primitives = None

    def set_period(self, value: float) -> None:
        """The ``publish_period``: one axis per tick (a state summary never waits behind all
        six recomputations), or at most this often from the prefix encodings."""
        self.period = float(value)
        if self.layer_timer is not None:
            self.destroy_timer(self.layer_timer)
            self.layer_timer = None
        if self.period > 0 and not self.prefixes and self.active:
            self.layer_timer = self.create_timer(self.period / 6,
                                                 self.checks.guard("layers", self.on_timer))

    def on_run(self, msg: String) -> None:
        """A trial run the segmenter announced (``rcbht/runs``)."""
        self.core.runs.announce(run_announcement(msg.data))

    def on_primitive(self, msg: String) -> None:
        received = time.time()
        self.take(segmenter_message(msg.data), received)

    def handed_over(self, data: dict) -> None:
        """A segmenter message that a segmenter in this process hands over as it sends it
        (see ``all_in_one``): no serialisation, no DDS, no check of a message this package
        built; the composer then takes no copy from the topic. A ``trial_start`` also
        announces its run (as ``rcbht/runs`` does)."""
        if not self.active:
            return  # a managed composer, inactive
        self.handed += 1
        if data.get("kind") == "trial_start":
            self.core.runs.announce(data)
        self.take(data, time.time())

    def take(self, data: dict, received: float) -> None:
        """A segmenter message, checked, that arrived at ``received`` (wall time)."""
        if data.get("kind") == "checkpoint":
            if self.summaries:
                summary = self.core.checkpoint(data, received)
                for hand_over in self.local_monitors:  # before the topic: less to wait
                    hand_over(summary)
                self.pub_sum.publish(to_json(summary))
            return
        if data.get("kind") == "prefix":
            if self.prefixes:
                self.pub_prefix.publish(to_json(self.core.prefix(data, received)))
                self.publish_prefix_layers()
            return
        self.core.primitive(data)
        if data.get("kind") == "primitive":
            self.dirty.add(data["axis"])

    def on_state(self, msg: String) -> None:
        self.state = state_name(msg.data)

    def watched(self) -> bool:
        """Someone subscribes to the layer topics (else they are not computed at all)."""
        return (self.pub_mc.get_subscription_count() + self.pub_llb.get_subscription_count()) > 0

    def on_timer(self) -> None:
        """Recompute the layers of the next axis that got new primitives (closed ones only)."""
        ax = next((a for a in self.core.closed if a in self.dirty), None)
        if ax is None or not self.watched():
            return
        self.dirty.discard(ax)
        self.publish_layers(ax, *self.core.axis_layers(ax))

    def publish_prefix_layers(self) -> None:
        """Every axis's layers of the latest prefix encoding, at most every publish_period
        (wall time)."""
        enc, now = self.core.last_prefix, time.monotonic()
        if self.period <= 0 or enc is None or now - self.published_at < self.period \
                or not self.watched():
            return
        self.published_at = now
        for ax, lay in enc.axes.items():
            self.publish_layers(ax, lay.composites, lay.behaviors)

    def publish_layers(self, ax: str, mcs, llbs) -> None:
        head = {"trial": self.core.trial, "axis": ax, "state": self.state}
        self.pub_mc.publish(to_json({**head, "composites": [asdict(m) for m in mcs]}))
        self.pub_llb.publish(to_json({**head, "behaviors": [behavior_dict(b) for b in llbs]}))


def main(args: list[str] | None = None) -> int:
    """``behavior_composer [--managed]`` (``--managed``: a lifecycle node)."""
    return run_node(BehaviorComposer, args)


def anytime_main(args: list[str] | None = None) -> int:
    """``anytime_composer``: the composer answering prefix messages only, at a lower CPU
    priority (``nice`` 10 by default); ``--managed``: a lifecycle node."""
    return run_node(BehaviorComposer, args, "anytime_composer", ANYTIME_PARAMS)


if __name__ == "__main__":
    sys.exit(main())
