"""One builder of a live session, for ``armimic record`` (``sessions.collect``) and the console.

Both front ends get the same devices and the same ``LiveConfig`` for a ``LiveSession`` (so the
same tracker, table plane, recorder settings and calibration rules); the console adds the mock
operator driving the real headset link (``SimulatedLink``).
"""

from __future__ import annotations

import dataclasses

from hal.config import HalConfig
from hal.factory import Devices, build_devices
from hal.mock.config import MockHeadsetConfig
from sessions.live import LiveConfig
from sessions.recorder import RecorderConfig


def session_devices(hal_config: HalConfig, *, task: str | None = None, seed: int | None = None,
                    realtime: bool = False, images: bool = True,
                    modality: str = "robot") -> Devices:  # fmt: skip
    """The devices of ``hal_config`` (not connected). task / seed / realtime override the mock
    world's; images=False stops the mock headset rendering egocentric images (slow); modality
    ``teleop`` puts the mock world in teleop mode (the hand drives the mock robot)."""
    world = dict(hal_config.world)
    if modality == "teleop":
        world["mode"] = "teleop"
    world.update({k: v for k, v in (("task", task), ("seed", seed)) if v is not None})
    world["realtime"] = realtime
    headset = hal_config.headset
    if not images and isinstance(headset, MockHeadsetConfig):
        headset = dataclasses.replace(headset, image_period_s=0)
    return build_devices(dataclasses.replace(hal_config, world=world, headset=headset))


def live_config(*, task: str, modality: str = "robot", operator: str = "",
                data_dir: str | None = None, realtime: bool = False,
                max_episode_s: float | None = None,
                no_environment: bool = False) -> LiveConfig:  # fmt: skip
    """The session settings both front ends use. realtime: a real-time loop never blocks on a
    full recorder queue (it counts drops); a stepped one waits, so it never drops.
    no_environment: record without the depth collision check (``LiveConfig``)."""
    return LiveConfig(modality=modality, task=task, operator=operator, data_dir=data_dir,
                      max_episode_s=max_episode_s, no_environment=no_environment,
                      recorder=RecorderConfig(block_when_full=not realtime))  # fmt: skip


class SimulatedLink:
    """The mock operator driving the real headset link: a ``QuestHeadsetLink`` on loopback and a
    ``HeadsetSimulator`` playing the mock world into it, the world restarting with the next seed
    whenever the operator's episode ends (the session follows: ``LiveSession`` docstring)."""

    def __init__(self, devices: Devices) -> None:
        from hal.quest.config import QuestConfig
        from hal.quest.link import QuestHeadsetLink
        from hal.quest.simulator import HeadsetSimulator
        from hal.quest.sources import WorldSource

        if devices.world is None:
            raise ValueError("SimulatedLink: the devices have no mock world to play")
        self.link = QuestHeadsetLink(QuestConfig(port=0))
        self.link.connect()
        source = WorldSource(devices.world, looping=True)
        self.simulator = HeadsetSimulator(self.link.url, self.link.token, source)
        self.devices = dataclasses.replace(devices, headset=self.link)

    def start(self) -> None:
        self.simulator.start()

    def stop(self) -> None:
        self.simulator.stop()
