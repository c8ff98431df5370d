"""Software in the loop: the swarm as separate processes, MAVLink inside each aircraft,
Zenoh between aircraft, a lockstep simulated clock.

Process layout (``shoal run SCENARIO --mode sitl [--hosts K]``):

* the launcher (this module's :func:`run_sitl`) opens a Zenoh router with the lockstep
  coordinator, spawns K host processes (``python -m shoal.sitl HOSTSPEC``: spawned,
  never forked), drives the clock, runs the mother ships, watches the hosts and merges
  their logs;
* a host process flies a subset of the aircraft. Each aircraft has its own JSBSim
  fleet (one aircraft: nothing it computes depends on which host it is on), its own
  MAVLink endpoint (a :class:`aircraft.vehicle.Vehicle` on its own UDP port, from its
  launch on), its own companion (:class:`aircraft.companion.Companion`, following
  telemetry, streaming bank targets) and its own Zenoh identity
  (:class:`comms.zenoh_link.NeighbourLink`). Guidance for an aircraft uses only its own
  telemetry and the neighbour states of the current tick in its table
  (:func:`decide_companion`).

Lockstep, deterministic by construction:

1. start: every host declares its links (subscriptions, queryables, then liveliness
   tokens), waits until each link has seen every other aircraft's token (so every
   subscription exists), publishes its tick-0 states and only then announces itself
   ready with those states; the coordinator sends tick 0 when every host is ready;
2. tick k: the tick message carries the launches of tick k (the launcher runs the
   mother ships on the states the hosts reported) and the roster of tick k: which
   aircraft have a tick-k state (all-to-all), or in which cell each one is (spatially
   keyed). Each companion waits for exactly the tick-k states of the roster's aircraft
   it must hear (all others, or those in its 3 x 3 cells); a state not delivered by the
   subscription within ``FETCH_AFTER_S`` (``FETCH_AFTER_MOVE_S`` when sender or receiver
   just changed cells, i.e. declared a new publisher or subscriptions) is fetched from
   the sender's queryable (``session.get``), so a sample lost to a not-yet-routed
   declaration costs time, not determinism. The decision takes those states sorted by
   id: arrival order and timing play no part;
3. the host steps its aircraft, publishes their tick-(k + 1) states and reports the
   tick done with those states (the launcher's input for tick k + 1).

Hence: two runs give identical logs, and any split of the swarm over hosts gives the
same trajectories bit for bit (tests/test_sitl.py). A host that dies is reported
(``lost_hosts``) and dropped from the roster; the others fly on.

The package, one module per concern:

* :mod:`shoal.sitl.launcher`: :func:`run_sitl`, the launcher (router, coordinator, hosts, mother
  ships, merged log and summary, the key store of a secured run);
* :mod:`shoal.sitl.host`: :func:`host_main`, one host process (``python -m shoal.sitl HOSTSPEC``);
* :mod:`shoal.sitl.host_aircraft`: :class:`~shoal.sitl.host_aircraft.HostAircraft`, one aircraft of a host;
* :mod:`shoal.sitl.plan`: what launcher and hosts agree on (the scenario check, the tick body);
* :mod:`shoal.sitl.decision`: one companion's decision (:func:`decide_companion`), also ``shoal fly``'s;
* :mod:`shoal.sitl.streamlog`: a host's log (:func:`read_stream_log`).

The names below are importable from ``shoal.sitl`` itself; each is loaded with its module on
first use, so that importing the package (``shoal fly`` takes the decision from it) does not
load the launcher's or the host's dependencies. The modules import everything at their top, no
function-local imports: none is needed against a cycle (nothing below shoal.sitl imports it),
and start-up is kept by the importers instead (shoal/cli.py imports :func:`run_sitl` inside
``shoal run --mode sitl``, so ``shoal --help`` loads none of this; the host process loads the
host's modules only, the launcher the launcher's).
"""

import importlib

#: public name -> the module of this package that defines it
_EXPORTS = {
    "run_sitl": "launcher", "EXCHANGES": "launcher",
    "host_main": "host", "OUT_OF_STEP": "host",
    "OwnState": "decision", "CompanionDecision": "decision", "decide_companion": "decision",
    "decide_from_pairs": "decision",
    "TickPlan": "plan", "encode_plan": "plan", "decode_plan": "plan",
    "read_stream_log": "streamlog",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(f"{__name__}.{module}"), name)
