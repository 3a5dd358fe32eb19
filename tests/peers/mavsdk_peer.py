"""MAVSDK (the native `mavsdk` 4.x Python binding, unmodified) against
`navbridge sitl` (PX4 flavour): connect, set the takeoff altitude (PX4's
MIS_TAKEOFF_ALT over the parameter protocol), arm, take off to it, offboard
velocity, land."""
import argparse
import asyncio

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from common import check, fail, free_udp_port, start, stop

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
SPEED = 4.0


async def until(what, timeout, probe):
    """Polls `probe` until it returns true (timeout only guards against hangs)."""
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while loop.time() < end:
        if await probe():
            return
        await asyncio.sleep(0.1)
    fail(f"{what} not within {timeout} s")


async def main():
    port = free_udp_port()
    sitl = start(args.bin, "sitl", "--env", "I", "--seed", "3", "--autopilot", "px4",
                 "--mavlink", f"udpout:127.0.0.1:{port}", "--speed", SPEED, "--duration", 150)
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=20.0)
            check(system is not None, "MAVSDK found the autopilot")
            check(await system.is_connected(), "connected")
            action = ActionAsync(system)
            offboard = OffboardAsync(system)
            telemetry = TelemetryAsync(system)
            # set_takeoff_altitude writes MIS_TAKEOFF_ALT (PARAM_SET, echoed
            # PARAM_VALUE); takeoff() then climbs to it.
            await action.set_takeoff_altitude(7.0)
            alt = await action.get_takeoff_altitude()
            check(abs(alt - 7.0) < 1e-3, f"takeoff altitude reads back {alt}")
            # MAVSDK streams offboard setpoints at 20 Hz of wall time, the
            # SITL counts PX4's offboard-loss timeout (COM_OF_LOSS_T, 1 s)
            # in vehicle time: at --speed 4 that is 250 ms of wall time, and
            # on CI's loaded 2 cores a starved peer once lost OFFBOARD
            # ("moved 4 m north in offboard not within 30 s"). 8 s of
            # vehicle time is 2 s of wall time: a stall, not a slow machine,
            # is what could still break it.
            param = ParamAsync(system)
            await param.set_param_float("COM_OF_LOSS_T", 8.0)
            loss = await param.get_param_float("COM_OF_LOSS_T")
            check(abs(loss - 8.0) < 1e-6, f"COM_OF_LOSS_T reads back {loss}")
            await action.arm()
            await until("armed", 20, telemetry.armed)
            print("ok: armed", flush=True)
            await action.takeoff()

            async def high():
                p = await telemetry.position()
                return p.relative_altitude_m > 6.7 and await telemetry.in_air()

            await until("at the takeoff altitude set through MAVSDK", 60, high)
            print("ok: took off to the altitude set through MAVSDK", flush=True)
            start_pos = (await telemetry.position_velocity_ned()).position
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.start()
            check(await offboard.is_active(), "offboard active")
            await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))

            async def moved():
                p = (await telemetry.position_velocity_ned()).position
                return p.north_m - start_pos.north_m > 4.0

            await until("moved 4 m north in offboard", 30, moved)
            print("ok: offboard velocity moves the vehicle", flush=True)
            await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
            await offboard.stop()
            await action.land()

            async def landed():
                return not await telemetry.in_air()

            await until("landed", 90, landed)
            await until("disarmed", 30, lambda: _not(telemetry.armed))
            print("ok: landed and disarmed", flush=True)
        print("PASS mavsdk", flush=True)
    finally:
        stop(sitl)


async def _not(probe):
    return not await probe()


asyncio.run(main())
