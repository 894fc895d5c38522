from __future__ import annotations

import pytest

from services.bus import (
    ArtefactKey,
    Channel,
    DriveKey,
    InvalidKey,
    artefact_key,
    drive_key,
    liveliness_key,
    liveliness_selector,
    parse_key,
)


def test_drive_keys_follow_the_design():
    assert drive_key("d1", "measurement") == "empc/drives/d1/measurement"
    assert drive_key("pmsm-2", Channel.TRUTH) == "empc/drives/pmsm-2/truth"
    assert artefact_key("pmsm-empsc", "3") == "empc/artefacts/pmsm-empsc/3"
    assert liveliness_key("d1") == "empc/drives/d1/alive/runtime"
    assert liveliness_selector("d1") == "empc/drives/d1/alive/*"


@pytest.mark.parametrize("bad", ["", "a/b", "*", "d$1", "d?", "d#", "-lead", "x" * 65, "with space"])
def test_drive_ids_that_would_break_a_key_are_refused(bad):
    with pytest.raises(InvalidKey, match="invalid drive id"):
        drive_key(bad, "status")


def test_unknown_channel_is_refused():
    with pytest.raises(InvalidKey, match="unknown channel"):
        drive_key("d1", "torque")


def test_parse_inverts_the_builders():
    for channel in Channel:
        key = drive_key("d1", channel)
        assert parse_key(key) == DriveKey("d1", channel)
        assert str(parse_key(key)) == key
    assert parse_key("empc/artefacts/law/1.2") == ArtefactKey("law", "1.2")


@pytest.mark.parametrize("bad", ["empc/drives/d1", "other/drives/d1/status", "empc/drives/d1/torque",
                                 "empc/drives/*/status"])
def test_parse_refuses_foreign_keys(bad):
    with pytest.raises(InvalidKey):
        parse_key(bad)
