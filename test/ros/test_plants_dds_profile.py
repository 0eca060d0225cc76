"""Every joint-space plant executable applies the large-message Fast DDS profile (issue 17).

A per-trial reference over Fast DDS's default 512 KB shared-memory segment can push out the
verdict sent just before it (repaired only at the writer's 3 s heartbeat; see
``test/systems/kuc1991/test_kuc1991_dds_profile.py``). The profile is applied before rclpy
creates the participant, and a profile or RMW the user chose is kept.
"""

import importlib
import os

import pytest

from ilc_ros.ros import dds

PLANTS = ['ilc_ros.systems.kuc1991.nodes.plant', 'ilc_ros.systems.arm.nodes.plant',
          'ilc_ros.systems.spacearm.nodes.plant']


@pytest.mark.parametrize('module', PLANTS)
def test_plant_main_applies_the_profile_before_rclpy(module, monkeypatch):
    plant = importlib.import_module(module)
    for name in (dds.ENV, dds.ENV_FASTDDS, 'RMW_IMPLEMENTATION'):
        monkeypatch.delenv(name, raising=False)
    seen = []
    monkeypatch.setattr(plant, 'run', lambda cls, args: seen.append(os.environ.get(dds.ENV))
                        or 0)
    assert plant.main([]) == 0
    assert seen == [dds.profile_path()] and os.path.isfile(seen[0])


@pytest.mark.parametrize('module', PLANTS)
def test_plant_main_keeps_the_users_choice(module, monkeypatch):
    plant = importlib.import_module(module)
    monkeypatch.setenv(dds.ENV, '/my/profile.xml')
    monkeypatch.setenv('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp')
    seen = []
    monkeypatch.setattr(plant, 'run', lambda cls, args: seen.append(
        (os.environ[dds.ENV], os.environ.get(dds.ENV_FASTDDS))) or 0)
    plant.main([])
    assert seen == [('/my/profile.xml', None)]
