"""MAVSDK's mission plugin (the native `mavsdk` 4.x binding, unmodified)
against `navbridge sitl` (PX4 flavour): upload a mission, download it back,
set the current item and see it in the mission progress, clear it."""
import argparse
import asyncio
import math

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan

from common import check, fail, free_udp_port, px4_to_global, start, stop

ap = argparse.ArgumentParser()
ap.add_argument("--bin", required=True)
args = ap.parse_args()
HOME = (47.397742, 8.545594)


def item(dn, de, alt, loiter):
    lat, lon = px4_to_global(HOME, dn, de)
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, is_fly_through=False,
                       loiter_time_s=loiter)


async def main():
    port = free_udp_port()
    sitl = start(args.bin, "sitl", "--env", "I", "--seed", "3", "--autopilot", "px4",
                 "--mavlink", f"udpout:127.0.0.1:{port}", "--speed", 2, "--duration", 150)
    try:
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(config) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            system = await mavsdk.first_autopilot(timeout_s=20.0)
            check(system is not None, "MAVSDK found the autopilot")
            mission = MissionAsync(system)
            plan = MissionPlan([item(20, 0, 10, 2.0), item(20, 30, 12, 0.0), item(0, 30, 8, 0.0)])
            await mission.upload_mission(plan)
            print("ok: uploaded 3 items", flush=True)
            back = await mission.download_mission()
            items = back.mission_items
            check(len(items) == 3, f"downloaded {len(items)} items")
            for want, got in zip(plan.mission_items, items):
                same = (abs(want.latitude_deg - got.latitude_deg) < 1e-6
                        and abs(want.longitude_deg - got.longitude_deg) < 1e-6
                        and abs(want.relative_altitude_m - got.relative_altitude_m) < 1e-3)
                check(same, f"item at {got.latitude_deg:.6f},{got.longitude_deg:.6f} {got.relative_altitude_m} m")
            check(abs(items[0].loiter_time_s - 2.0) < 1e-3, "loiter time kept")
            await mission.set_current_mission_item(1)
            loop = asyncio.get_running_loop()
            end = loop.time() + 20
            while loop.time() < end:
                p = await mission.mission_progress()
                if p.current == 1 and p.total == 3:
                    break
                await asyncio.sleep(0.2)
            else:
                fail("mission progress never showed item 1 of 3")
            print("ok: set_current_mission_item -> progress 1 of 3", flush=True)
            await mission.clear_mission()
            back = await mission.download_mission()
            check(len(back.mission_items) == 0, "empty after clear_mission")
        print("PASS mission_mavsdk", flush=True)
    finally:
        stop(sitl)


asyncio.run(main())
