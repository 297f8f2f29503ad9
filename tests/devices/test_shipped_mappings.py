"""Every shipped controller profile has a shipped mapping of the default face, naming only its controls."""

from pathlib import Path

import pytest

from devices.hid_report import load_profiles as load_hid_profiles
from devices.midi_profiles import load_profiles as load_midi_profiles
from puppet.live.mapping import load_mapping
from puppet.live.rig import shipped_mapping

ROOT = Path(__file__).resolve().parents[2]


def midi_profiles():
    return list(load_midi_profiles())


def hid_profiles():
    return list(load_hid_profiles().values())


@pytest.mark.parametrize("profile", midi_profiles(), ids=lambda p: p.id)
def test_each_midi_profile_has_a_mapping(profile):
    path = shipped_mapping(f"midi://anything?profile={profile.id}")
    assert path is not None and path.name == f"{profile.id}_default.toml"
    mapping = load_mapping(path, k=6)
    names = {c.name for c in profile.controls}
    assert mapping.controls() <= names, mapping.controls() - names


@pytest.mark.parametrize("profile", hid_profiles(), ids=lambda p: p.name)
def test_each_hid_profile_has_a_mapping(profile):
    path = shipped_mapping(f"hid://0000:0000?profile={profile.name}")
    assert path is not None and path.name == f"{profile.name}_default.toml"
    mapping = load_mapping(path, k=6)
    fields = {f.name for layout in profile.reports for f in layout.fields}
    assert mapping.controls() <= fields, mapping.controls() - fields


def test_keyboard_sim_gamepad_serial_and_osc_mappings():
    for spec in (
        "keyboard://",
        "sim://mappings/sim_demo.toml",
        "gamepad://0",
        "serial:///dev/ttyACM0",
        "osc://127.0.0.1:9000",
    ):
        path = shipped_mapping(spec)
        assert path is not None, spec
        load_mapping(path, k=6)
