"""One companion against a simulated vehicle, over a real MAVLink UDP socket.

aircraft.vehicle.Vehicle is shoal's ArduPlane-like autopilot (a JSBSim airframe behind a
MAVLink 2 endpoint on 127.0.0.1); aircraft.companion.Companion is what runs beside a real
ArduPlane: it arms, selects GUIDED and streams a bank angle as SET_ATTITUDE_TARGET. Both
are stepped here on one simulated clock (companion, then vehicle, 1/60 s each), so the run
is fast and repeatable; every message still crosses a UDP socket.

Run:  python examples/companion_vehicle.py
"""

import math

from aircraft.companion import Companion, CompanionConfig
from aircraft.vehicle import Vehicle, VehicleConfig
from comms.ardupilot import PlaneMode

DT_S = 1.0 / 60.0  # one step of both, simulated seconds
BANK_RAD = math.radians(20.0)  # the bank to fly, right wing down


def fly(seconds, until=lambda: False):
    """Step companion and vehicle for ``seconds`` (simulated) or until ``until()`` holds."""
    for _ in range(int(round(seconds / DT_S))):
        companion.step(DT_S)
        if until():
            return True
        vehicle.step(DT_S)
    return False


# port=0: the vehicle binds any free UDP port; the companion sends to that address
with Vehicle(VehicleConfig(port=0, sysid=1, start_armed=False)) as vehicle, \
        Companion(CompanionConfig(vehicle=vehicle.address, target_system=1)) as companion:
    print(f"vehicle on udp {vehicle.address[0]}:{vehicle.address[1]}")
    fly(1.0)  # hear its heartbeat and first telemetry
    view = companion.view  # what the companion knows, from the telemetry alone (a snapshot)
    print(f"heard: mode {view.mode.name}, armed {view.armed}")

    arm, guided = companion.arm(), companion.set_mode(PlaneMode.GUIDED)
    fly(2.0, until=lambda: arm.done and guided.done)
    print(f"arm accepted {arm.accepted}, GUIDED accepted {guided.accepted}")

    companion.set_bank(BANK_RAD)
    companion.start_streaming()
    fly(3.0)  # the roll loop settles on the bank
    before = companion.view
    fly(3.0)
    view = companion.view
    course0, t0 = before.course_rad, before.position_time_s
    turned = (view.course_rad - course0 + math.pi) % (2 * math.pi) - math.pi
    rate = turned / (view.position_time_s - t0)
    # a coordinated turn: course rate = -g tan(bank) / V (clockwise for a right bank)
    expected = -9.80665 * math.tan(BANK_RAD) / view.ground_speed_m_s
    print(f"bank flown {math.degrees(view.bank_rad):.1f} deg, mode {view.mode.name}")
    print(f"course rate {rate:+.4f} rad/s (coordinated turn: {expected:+.4f})")
    print(f"attitude targets sent {companion.counters.attitude_targets_sent}, "
          f"applied {vehicle.counters.attitude_targets_applied}")
