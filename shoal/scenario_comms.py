"""The comms sections of a scenario file: ``[faults]`` (faults on the neighbour-state
exchange, comms.faults) and ``[stale]`` (guidance on stale neighbour states,
guidance.stale), read by the schema engine (:mod:`shoal.schema`);
:func:`shoal.scenario.parse` calls :func:`parse_faults` and :func:`parse_stale`.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from guidance.stale import LOST_RULES, PREDICTIONS, StaleSpec
from comms import faults as fm
from comms.faults import FaultSpec
from shoal.errors import quote
from shoal.schema import MAX_SEED, Key, Section, positive

if TYPE_CHECKING:
    from shoal.scenario import GroupSpec

# --------------------------------------------------------------------------- faults

SCOPE_KEYS = {
    "senders": Key("ints", default=None, lo=0, doc="aircraft ids whose messages this rule hits (default all)"),
    "receivers": Key("ints", default=None, lo=0, doc="aircraft ids receiving (default all)"),
    "pairs": Key("pairs", default=None, doc="only these [sender, receiver] links"),
    "from_s": Key("float", default=0.0, lo=0.0, unit="s", doc="window start (message send time)"),
    "until_s": Key("float", default=math.inf, lo=0.0, unit="s", doc="window end"),
}

FAULT_KEYS = {
    "seed": Key("int", default=0, lo=0, hi=MAX_SEED, doc="seed of every fault decision (the sweep's seed key)"),
    "loss": Key("tables", default=None, doc="independent loss: p, plus scope keys"),
    "burst_loss": Key("tables", default=None,
                      doc="Gilbert-Elliott loss: p_enter, p_exit, loss_good, loss_bad, plus scope keys"),
    "delay": Key("tables", default=None,
                 doc="delay_s, jitter_s, distribution ('uniform' or 'normal'), reorder, plus scope keys"),
    "rate_limit": Key("tables", default=None, doc="hz, plus scope keys"),
    "partition": Key("tables", default=None,
                     doc="groups (names) or sides (lists of ids) that hear nothing from each other; from_s, until_s"),
    "silent": Key("tables", default=None, doc="aircraft (ids) that publish nothing; from_s, until_s"),
    "mavlink_cut": Key("tables", default=None,
                       doc="aircraft (ids) whose companion-autopilot link is cut at at_s (until until_s); "
                            "MAVLink in the loop only"),
}

LOSS_KEYS = {"p": Key("float", required=True, lo=0.0, hi=1.0, doc="loss probability per message")} | SCOPE_KEYS
BURST_KEYS = {
    "p_enter": Key("float", required=True, lo=0.0, hi=1.0, doc="P(good -> bad) per message"),
    "p_exit": Key("float", required=True, lo=0.0, lo_open=True, hi=1.0,
                  doc="P(bad -> good) per message; mean burst 1 / p_exit"),
    "loss_good": Key("float", default=0.0, lo=0.0, hi=1.0),
    "loss_bad": Key("float", default=1.0, lo=0.0, hi=1.0),
} | SCOPE_KEYS
DELAY_KEYS = {
    "delay_s": Key("float", default=0.0, lo=0.0, hi=60.0, unit="s", doc="fixed delay"),
    "jitter_s": Key("float", default=0.0, lo=0.0, hi=60.0, unit="s",
                    doc="uniform: + U(0, jitter); normal: + |N(0, jitter)| clipped at 3 jitter"),
    "distribution": Key("str", default="uniform", doc="'uniform' or 'normal'"),
    "reorder": Key("bool", default=True, doc="false: FIFO per link"),
} | SCOPE_KEYS
RATE_KEYS = {"hz": positive("Hz", required=True, doc="at most this many messages per second per link")} | SCOPE_KEYS
PARTITION_KEYS = {
    "groups": Key("list", default=None, doc="group names, each group one side"),
    "sides": Key("list", default=None, doc="lists of aircraft ids, each list one side"),
    "from_s": SCOPE_KEYS["from_s"], "until_s": SCOPE_KEYS["until_s"],
}
SILENT_KEYS = {"aircraft": Key("ints", required=True, lo=0),
               "from_s": SCOPE_KEYS["from_s"], "until_s": SCOPE_KEYS["until_s"]}
CUT_KEYS = {"aircraft": Key("ints", required=True, lo=0),
            "at_s": Key("float", required=True, lo=0.0, unit="s"),
            "until_s": SCOPE_KEYS["until_s"]}

STALE_KEYS = {
    "enabled": Key("bool", default=True,
                   doc="false: fly on the last received states as if current (the naive baseline)"),
    "predict": Key("str", default="constant_turn", doc="constant_turn, constant_course or none"),
    "rate_trust_s": Key("float", default=0.5, lo=0.0, unit="s",
                        doc="an older neighbour turn rate is replaced by the worst case"),
    "rate_change_max": Key("float", default=math.inf, lo=0.0, lo_open=True, unit="rad/s^2",
                           doc="finite: a neighbour's turn rate is within this x age of its last "
                                "value (roll-limited airframes); replaces rate_trust_s"),
    "margin": Key("bool", default=True, doc="widen the C3BF's working radius (r plus its margin: the fixed-wing roll response or the kinematic step) by the prediction's error bound"),
    "margin_cap_r": Key("float", default=2.0, lo=0.0, doc="the widening is at most this many C3BF working radii (r plus its margin)"),
    "margin_rise": Key("float", default=0.5, lo=0.0, unit="s/s",
                       doc="the margin uses a persistent age that rises at most this fast "
                            "(a fixed delay gets its margin, independent loss almost none)"),
    "lost_after_s": positive("s", default=1.0, doc="a neighbour silent this long is lost"),
    "lost": Key("str", default="obstacle",
                doc="obstacle: keep a lost neighbour as a non-cooperating obstacle; forget: drop it"),
    "forget_after_s": positive("s", default=10.0, doc="a neighbour silent this long is dropped"),
}


def parse_stale(file: str, table) -> StaleSpec:
    s = Section(file, "stale", table, STALE_KEYS)
    vals = s.values()
    if vals["predict"] not in PREDICTIONS:
        s.fail("predict", f"expected one of {', '.join(PREDICTIONS)}, got {quote(vals['predict'])}")
    if vals["lost"] not in LOST_RULES:
        s.fail("lost", f"expected one of {', '.join(LOST_RULES)}, got {quote(vals['lost'])}")
    if vals["forget_after_s"] < vals["lost_after_s"]:
        s.fail("forget_after_s", f"must not be below lost_after_s ({vals['lost_after_s']:g} s)")
    return StaleSpec(**vals)


def parse_faults(file: str, table, groups: tuple[GroupSpec, ...]) -> FaultSpec:
    s = Section(file, "faults", table, FAULT_KEYS)
    n = sum(g.count for g in groups)
    names = {g.name: g for g in groups}
    rules: list = []
    cuts: list = []

    def ids_ok(sec: Section, key: str, ids) -> None:
        if ids is not None and max(ids) >= n:
            sec.fail(key, f"aircraft id {max(ids)} does not exist (ids run 0..{n - 1})")

    def window(sec: Section, lo_key: str) -> tuple[float, float]:
        lo, hi = sec.get(lo_key), sec.get("until_s")
        if hi <= lo:
            sec.fail("until_s", f"must be after {lo_key} ({lo:g} s), got {hi:g}")
        return lo, hi

    def scope(sec: Section) -> fm.Scope:
        for key in ("senders", "receivers"):
            ids_ok(sec, key, sec.get(key))
        pairs = sec.get("pairs")
        if pairs is not None:
            for a, b in pairs:
                if a >= n or b >= n:
                    sec.fail("pairs", f"[{a}, {b}] names an aircraft that does not exist (ids 0..{n - 1})")
        lo, hi = window(sec, "from_s")
        return fm.Scope(senders=sec.get("senders"), receivers=sec.get("receivers"), pairs=pairs,
                        from_s=lo, until_s=hi)

    for kind in ("silent", "partition", "rate_limit", "loss", "burst_loss", "delay", "mavlink_cut"):
        entries = s.get(kind)
        for k, entry in enumerate(entries or ()):
            where = f"faults.{kind}" + (f"[{k}]" if len(entries) > 1 else "")
            if kind == "loss":
                sec = Section(file, where, entry, LOSS_KEYS)
                rules.append(fm.Loss(p=sec.get("p"), scope=scope(sec)))
            elif kind == "burst_loss":
                sec = Section(file, where, entry, BURST_KEYS)
                rules.append(fm.BurstLoss(p_enter=sec.get("p_enter"), p_exit=sec.get("p_exit"),
                                          loss_good=sec.get("loss_good"), loss_bad=sec.get("loss_bad"),
                                          scope=scope(sec)))
            elif kind == "delay":
                sec = Section(file, where, entry, DELAY_KEYS)
                dist = sec.get("distribution")
                if dist not in ("uniform", "normal"):
                    sec.fail("distribution", f"expected 'uniform' or 'normal', got {quote(dist)}")
                rules.append(fm.Delay(delay_s=sec.get("delay_s"), jitter_s=sec.get("jitter_s"),
                                      distribution=dist, reorder=sec.get("reorder"), scope=scope(sec)))
            elif kind == "rate_limit":
                sec = Section(file, where, entry, RATE_KEYS)
                rules.append(fm.RateLimit(hz=sec.get("hz"), scope=scope(sec)))
            elif kind == "partition":
                sec = Section(file, where, entry, PARTITION_KEYS)
                lo, hi = window(sec, "from_s")
                gr, sides = entry.get("groups"), entry.get("sides")
                if (gr is None) == (sides is None):
                    sec.fail(None, "give either groups (group names) or sides (lists of aircraft ids)")
                if gr is not None:
                    if not (isinstance(gr, list) and len(gr) >= 2 and all(isinstance(g, str) for g in gr)):
                        sec.fail("groups", f"expected a list of at least two group names, got {quote(gr)}")
                    for g in gr:
                        if g not in names:
                            sec.fail("groups", f"no group named {quote(g)}; groups are {sorted(names)}")
                    offs = {}
                    off = 0
                    for g in groups:
                        offs[g.name] = tuple(range(off, off + g.count))
                        off += g.count
                    side_ids = tuple(offs[g] for g in gr)
                else:
                    if not (isinstance(sides, list) and len(sides) >= 2 and all(
                            isinstance(x, list) and x and all(isinstance(i, int) and not isinstance(i, bool)
                                                              for i in x) for x in sides)):
                        sec.fail("sides", f"expected a list of at least two lists of aircraft ids, got {quote(sides)}")
                    side_ids = tuple(tuple(int(i) for i in x) for x in sides)
                    flat = [i for x in side_ids for i in x]
                    if len(set(flat)) != len(flat):
                        sec.fail("sides", "an aircraft is on two sides")
                    if min(flat) < 0 or max(flat) >= n:
                        sec.fail("sides", f"aircraft ids run 0..{n - 1}")
                rules.append(fm.Partition(sides=side_ids, from_s=lo, until_s=hi))
            elif kind == "silent":
                sec = Section(file, where, entry, SILENT_KEYS)
                ids_ok(sec, "aircraft", sec.get("aircraft"))
                lo, hi = window(sec, "from_s")
                rules.append(fm.Silent(aircraft=sec.get("aircraft"), from_s=lo, until_s=hi))
            else:
                sec = Section(file, where, entry, CUT_KEYS)
                ids_ok(sec, "aircraft", sec.get("aircraft"))
                lo, hi = window(sec, "at_s")
                cuts.append(fm.MavlinkCut(aircraft=sec.get("aircraft"), at_s=lo, until_s=hi))
    return FaultSpec(seed=s.get("seed"), rules=tuple(rules), mavlink_cuts=tuple(cuts))
