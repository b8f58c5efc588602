"""behavior_composer: closed primitives in; MCs/LLBs as they change and state summaries out."""

from __future__ import annotations

import sys
from dataclasses import asdict

from rclpy.node import Node
from std_msgs.msg import String

from ..online import ComposerCore
from ..serialize import behavior_dict
from ..taxonomy import load_config
from ..taxonomy.behaviors import behaviors
from ..taxonomy.composites import compose
from ..taxonomy.primitives import clean_primitives
from .common import TOPICS, declare, from_json, latched, reliable, run, to_json

PARAMS = {
    "profile": "online",     # taxonomy threshold profile; must match the segmenter's
    "publish_period": 0.2,   # s between updates of rcbht/composites and rcbht/behaviors
}


class BehaviorComposer(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("behavior_composer", **kwargs)
        p = declare(self, PARAMS)
        self.config = load_config(p["profile"])
        self.core = ComposerCore(self.config)
        self.dirty: set[str] = set()
        self.state = ""
        self.pub_mc = self.create_publisher(String, TOPICS["composites"], reliable(100))
        self.pub_llb = self.create_publisher(String, TOPICS["behaviors"], reliable(100))
        self.pub_sum = self.create_publisher(String, TOPICS["summary"], latched(20))
        self.create_subscription(String, TOPICS["primitives"], self.on_primitive, reliable())
        self.create_subscription(String, TOPICS["state"], self.on_state, latched(1))
        self.create_timer(float(p["publish_period"]), self.on_timer)

    def on_primitive(self, msg: String) -> None:
        data = from_json(msg)
        if data.get("kind") == "checkpoint":
            self.pub_sum.publish(to_json(self.core.checkpoint(data)))
            return
        self.core.primitive(data)
        if data.get("kind") == "primitive":
            self.dirty.add(data["axis"])

    def on_state(self, msg: String) -> None:
        self.state = msg.data

    def on_timer(self) -> None:
        """Recompute the layers of the axes that got new primitives (closed ones only)."""
        cfg = self.config
        for ax, prims in self.core.layers().items():
            if ax not in self.dirty:
                continue
            cleaned = clean_primitives([p.copy() for p in prims], cfg.prim["merge_amp_ratio"],
                                       cfg.prim["merge_dur_ratio"])
            mcs = compose(cleaned, None, cfg.mc)
            head = {"trial": self.core.trial, "axis": ax, "state": self.state}
            self.pub_mc.publish(to_json({**head, "composites": [asdict(m) for m in mcs]}))
            llbs = [behavior_dict(b) for b in behaviors(mcs, cfg.llb)]
            self.pub_llb.publish(to_json({**head, "behaviors": llbs}))
        self.dirty.clear()


def main(args: list[str] | None = None) -> int:
    return run(lambda: [BehaviorComposer()], args if args is not None else sys.argv)


if __name__ == "__main__":
    sys.exit(main())
