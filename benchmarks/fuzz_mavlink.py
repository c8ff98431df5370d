"""Fuzz the simulated vehicle's MAVLink handler path: mutated frames of every message it handles.

Frames of every message :mod:`aircraft.vehicle` acts on (HEARTBEAT, SET_MODE,
SET_ATTITUDE_TARGET, COMMAND_LONG and COMMAND_INT with each command it knows and others,
PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET, REQUEST_DATA_STREAM) are built with
hostile field values (NaN, +-inf, +-1e38, integer extremes, random; targets and commands
mostly the ones the vehicle answers, parameter names its own) and then mutated, one way per
frame:

* ``fields``: the hostile values alone (a valid frame);
* ``payload``: random payload bytes overwritten, the CRC made good again (reaches the handler
  with values no encoder would write);
* ``truncate``: cut short at a random byte;
* ``bitflip``: one to four bits flipped anywhere (CRC left as it is);
* ``wrong_id``: the message id changed to another (known or not), the CRC made good for the
  new id, so the payload is read as another message;
* ``header``: system, component, sequence or incompatibility flags changed.

Each frame goes through the vehicle's own path in process: ``FrameParser.parse_datagram``
(the splitter :class:`comms.mavlink_link.UdpLink` uses), ``comms.mavlink_messages.decode``
and ``Vehicle._handle``; every 50 frames the vehicle is stepped by 1/60 s (the guided
update, JSBSim, the state check and telemetry of :meth:`Vehicle.publish`). Counted:
exceptions out of the handler path (must be 0) and steps after which the flight state was
not finite (must be 0; the vehicle would restore it, ``nonfinite_recoveries``). A fresh
vehicle every ``--per-vehicle`` frames. Its answers go to a local socket (a fixed peer), not
read.

Run on demand: ``.venv/bin/python benchmarks/fuzz_mavlink.py [--frames 1000000] [--doc FILE]``.
"""

from __future__ import annotations

import argparse
import math
import random
import socket
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from pymavlink.dialects.v20 import ardupilotmega as m2  # noqa: E402

from _doc import load, write_doc  # noqa: E402

from aircraft.vehicle import Vehicle, VehicleConfig  # noqa: E402
from comms import ardupilot as ap  # noqa: E402
from comms.mavlink_link import FrameParser  # noqa: E402
from comms.mavlink_messages import Received, decode  # noqa: E402

SYSID = 1
DT_S = 1.0 / 60.0
STEP_EVERY = 50

#: the messages the vehicle handles
MESSAGES = (m2.MAVLink_heartbeat_message, m2.MAVLink_set_mode_message, m2.MAVLink_set_attitude_target_message,
            m2.MAVLink_command_long_message, m2.MAVLink_command_int_message,
            m2.MAVLink_param_request_list_message, m2.MAVLink_param_request_read_message,
            m2.MAVLink_param_set_message, m2.MAVLink_request_data_stream_message)
#: the commands the vehicle knows
COMMANDS = (m2.MAV_CMD_DO_SET_MODE, m2.MAV_CMD_COMPONENT_ARM_DISARM, m2.MAV_CMD_DO_CHANGE_SPEED,
            m2.MAV_CMD_DO_CHANGE_ALTITUDE, m2.MAV_CMD_DO_REPOSITION, m2.MAV_CMD_SET_MESSAGE_INTERVAL,
            m2.MAV_CMD_GET_MESSAGE_INTERVAL, m2.MAV_CMD_REQUEST_MESSAGE, m2.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
MUTATIONS = (("fields", 0.40), ("payload", 0.15), ("truncate", 0.12), ("bitflip", 0.13), ("wrong_id", 0.12),
             ("header", 0.08))
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e38, -1e38, 3.4e38, -3.4e38, 1e-38, 1.0, -1.0,
                  21196.0, 15.0, 12.0, 6.0, -1.0, -2.0)
INT_RANGES = {"uint8_t": (0, 0xFF), "int8_t": (-0x80, 0x7F), "uint16_t": (0, 0xFFFF), "int16_t": (-0x8000, 0x7FFF),
              "uint32_t": (0, 0xFFFFFFFF), "int32_t": (-0x80000000, 0x7FFFFFFF), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-2**63, 2**63 - 1)}


class Fuzzer:
    """Makes mutated frames (bytes) for one vehicle's parameter names."""

    def __init__(self, rng: random.Random, param_names: tuple[str, ...]) -> None:
        self.rng = rng
        self.param_names = param_names
        self.mav = m2.MAVLink(None, srcSystem=255, srcComponent=190)
        self.known_ids = sorted(m2.mavlink_map)
        self.kinds = [k for k, _ in MUTATIONS]
        self.weights = [w for _, w in MUTATIONS]

    def _float(self) -> float:
        r = self.rng.random()
        if r < 0.45:
            return self.rng.choice(SPECIAL_FLOATS)
        if r < 0.8:
            return self.rng.uniform(-100.0, 100.0)
        return self.rng.uniform(-1e7, 1e7)

    def _int(self, t: str) -> int:
        lo, hi = INT_RANGES[t]
        r = self.rng.random()
        if r < 0.3:
            return self.rng.choice((lo, hi, 0, 1, min(hi, 255)))
        if r < 0.6:
            return self.rng.randrange(max(lo, -300), min(hi, 300) + 1)
        return self.rng.randint(lo, hi)

    def message(self, cls):
        rng = self.rng
        kw = {}
        for name, t in zip(cls.fieldnames, cls.fieldtypes):
            n = cls.array_lengths[cls.ordered_fieldnames.index(name)] if name in cls.ordered_fieldnames else 0
            if t == "char":
                kw[name] = (rng.choice(self.param_names).encode() if rng.random() < 0.8
                            else bytes(rng.randrange(1, 256) for _ in range(rng.randrange(17))))[:16]
            elif t in ("float", "double"):
                kw[name] = [self._float() for _ in range(n)] if n else self._float()
            else:
                kw[name] = [self._int(t) for _ in range(n)] if n else self._int(t)
        # mostly addressed to the vehicle, with commands and modes it knows
        if "target_system" in kw and rng.random() < 0.85:
            kw["target_system"] = rng.choice((SYSID, SYSID, SYSID, 0))
        if "target_component" in kw and rng.random() < 0.85:
            kw["target_component"] = rng.choice((1, 1, 0))
        if "command" in kw and rng.random() < 0.85:
            kw["command"] = rng.choice(COMMANDS)
        if cls is m2.MAVLink_set_mode_message and rng.random() < 0.7:
            kw["base_mode"] = m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            kw["custom_mode"] = int(rng.choice(list(ap.SIMULATED_MODES)))
        if cls is m2.MAVLink_set_attitude_target_message and rng.random() < 0.5:
            kw["type_mask"] = ap.ATTITUDE_TARGET_ROLL_ONLY
        if cls is m2.MAVLink_command_long_message and kw.get("command") == m2.MAV_CMD_DO_SET_MODE \
                and rng.random() < 0.7:
            kw["param1"] = float(m2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
            kw["param2"] = float(rng.choice(list(ap.SIMULATED_MODES)))
        return cls(**kw)

    def frame(self) -> tuple[str, bytes]:
        rng = self.rng
        kind = rng.choices(self.kinds, self.weights)[0]
        buf = bytearray(self.message(rng.choice(MESSAGES)).pack(self.mav))
        plen = buf[1]
        if kind == "payload" and plen:
            for _ in range(rng.randrange(1, 5)):
                buf[10 + rng.randrange(plen)] = rng.randrange(256)
            _fix_crc(buf)
        elif kind == "truncate":
            buf = buf[:rng.randrange(len(buf))]
        elif kind == "bitflip":
            for _ in range(rng.randrange(1, 5)):
                i = rng.randrange(len(buf))
                buf[i] ^= 1 << rng.randrange(8)
        elif kind == "wrong_id":
            new = rng.choice(self.known_ids) if rng.random() < 0.8 else rng.randrange(1 << 24)
            buf[7], buf[8], buf[9] = new & 0xFF, (new >> 8) & 0xFF, (new >> 16) & 0xFF
            _fix_crc(buf)
        elif kind == "header":
            which = rng.randrange(4)
            if which == 0:
                buf[5] = rng.randrange(256)  # system
            elif which == 1:
                buf[6] = rng.randrange(256)  # component
            elif which == 2:
                buf[4] = rng.randrange(256)  # sequence
            else:
                buf[2] = rng.randrange(256)  # incompatibility flags
            _fix_crc(buf)
        return kind, bytes(buf)


def _fix_crc(buf: bytearray) -> None:
    """Recompute the MAVLink 2 CRC of ``buf`` in place (when its message id is known and it fits)."""
    plen = buf[1]
    if len(buf) < 10 + plen + 2:
        return
    msg_id = buf[7] | (buf[8] << 8) | (buf[9] << 16)
    cls = m2.mavlink_map.get(msg_id)
    if cls is None:
        return
    crc = m2.x25crc(bytes(buf[1:10 + plen]))
    crc.accumulate(bytes([cls.crc_extra]))
    buf[10 + plen] = crc.crc & 0xFF
    buf[11 + plen] = crc.crc >> 8


def run(frames: int, per_vehicle: int, seed: int) -> dict:
    rng = random.Random(seed)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    addr = sink.getsockname()
    out = dict(frames=0, handler_exceptions=0, nonfinite_states=0, recoveries=0, messages_handled=0, steps=0,
               vehicles=0, refused_params=0, commands=0, controller_refused=0)
    kinds = Counter()
    parsed = Counter()
    t0 = time.perf_counter()
    try:
        done = 0
        while done < frames:
            n = min(per_vehicle, frames - done)
            with Vehicle(VehicleConfig(port=0, sysid=SYSID, gcs=(addr,), epoch_unix_s=0.0)) as v:
                out["vehicles"] += 1
                fz = Fuzzer(rng, v.param_names)
                parser = FrameParser()
                for k in range(n):
                    kind, data = fz.frame()
                    kinds[kind] += 1
                    now = v.time_s
                    try:
                        for m in parser.parse_datagram(data):
                            dom = decode(m)
                            if dom is None:
                                continue
                            parsed[type(dom).__name__] += 1
                            out["messages_handled"] += 1
                            v._handle(Received(dom, m.get_srcSystem(), m.get_srcComponent(), addr), now)
                    except Exception as exc:  # what the benchmark is looking for
                        out["handler_exceptions"] += 1
                        if out["handler_exceptions"] <= 5:
                            print(f"handler exception on a {kind} frame {data.hex()}: {exc!r}", flush=True)
                    if (k + 1) % STEP_EVERY == 0:
                        try:
                            v._update_guided(now)
                            v.fleet.step(DT_S)
                            out["steps"] += 1
                            if not v.state_finite():
                                out["nonfinite_states"] += 1
                            v.publish(v.time_s)
                        except Exception as exc:
                            out["handler_exceptions"] += 1
                            print(f"step exception: {exc!r}", flush=True)
                c = v.counters
                out["recoveries"] += c.nonfinite_recoveries
                out["refused_params"] += c.param_sets_rejected
                out["commands"] += c.commands_rx
                out["controller_refused"] += c.controller_refused
                done += n
                out["frames"] = done
                lc = parser.counters
                print(f"{done:8d} frames, {time.perf_counter() - t0:6.1f} s: exceptions {out['handler_exceptions']}, "
                      f"non-finite {out['nonfinite_states']}; last vehicle: parser ok {lc.frames_rx}, dropped "
                      f"{lc.frames_dropped}, t = {v.time_s:.0f} s, mode {v.plane_mode.name}", flush=True)
    finally:
        sink.close()
    out["wall_s"] = time.perf_counter() - t0
    out["kinds"] = dict(kinds)
    out["parsed"] = dict(parsed)
    return out


def main() -> int:
    ap_ = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap_.add_argument("--frames", type=int, default=1_000_000)
    ap_.add_argument("--per-vehicle", type=int, default=100_000)
    ap_.add_argument("--seed", type=int, default=14)
    ap_.add_argument("--doc", type=Path, default=None, help="write the figures as a markdown page here")
    args = ap_.parse_args()
    load0 = load()
    r = run(args.frames, args.per_vehicle, args.seed)
    rate = r["frames"] / r["wall_s"]
    summary = (f"{r['frames']} frames ({', '.join(f'{k} {n}' for k, n in sorted(r['kinds'].items()))}) in "
               f"{r['wall_s']:.0f} s ({rate:.0f} frames/s), {r['vehicles']} vehicles, {r['steps']} steps: "
               f"{r['handler_exceptions']} handler exceptions, {r['nonfinite_states']} non-finite states, "
               f"{r['recoveries']} recoveries; {r['messages_handled']} messages reached the handler, "
               f"{r['commands']} commands, {r['refused_params']} parameter sets refused")
    print(summary)
    if args.doc is not None:
        body = [f"Seed {args.seed}, a fresh vehicle every {args.per_vehicle} frames, stepped every {STEP_EVERY} "
                "frames (profile: the script's docstring).", "",
                "| figure | value |", "| --- | --- |",
                f"| frames | {r['frames']} |", f"| wall time | {r['wall_s']:.0f} s |", f"| rate | {rate:.0f} frames/s |",
                f"| handler exceptions | **{r['handler_exceptions']}** |",
                f"| non-finite states after a step | **{r['nonfinite_states']}** |",
                f"| state recoveries | {r['recoveries']} |",
                f"| messages that reached the handler | {r['messages_handled']} |",
                f"| commands handled | {r['commands']} |", f"| parameter sets refused | {r['refused_params']} |",
                f"| vehicles / steps | {r['vehicles']} / {r['steps']} |", "",
                "Frames by mutation: " + ", ".join(f"{k} {n}" for k, n in sorted(r["kinds"].items())) + ".", "",
                "Messages decoded, by type: " + ", ".join(f"{k} {n}" for k, n in sorted(r["parsed"].items())) + "."]
        write_doc(args.doc, "MAVLink fuzz of the simulated vehicle", body, load0)
    return 0 if r["handler_exceptions"] == 0 and r["nonfinite_states"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
