from __future__ import annotations

import json
import math

import pytest

from services.bus import (
    SCHEMA_VERSION,
    Command,
    DecodeError,
    Measurement,
    Status,
    Truth,
    decode,
    decode_key,
    drive_key,
    encode,
)


def _truth(n: int = 3) -> Truth:
    return Truth(
        seq=4, stamp=10, t=[0.1 * k for k in range(n)], theta_e=[0.5] * n, omega_m=[200.0] * n,
        tau_m=[0.01] * n, i_abc=[(1.0, -0.5, -0.5)] * n, i_dq=[(0.0, 1.0)] * n,
    )


EXAMPLES = [
    Measurement(seq=0, stamp=1, t=0.0, theta_e=1.0, omega_m=209.4, i_dq=(0.1, -2.0)),
    Command(seq=1, stamp=2, t=0.0, measurement_seq=0, i_q_ref=1.5, omega_ref=209.4,
            controller="pmsm-empsc@1"),
    Status(seq=2, stamp=3, node="runtime", state="ok", period=1e-4, counters={"lost": 2.0}),
    _truth(),
]


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_is_exact(message):
    data = encode(message)
    assert isinstance(data, bytes)
    assert decode(data, type(message)) == message
    assert json.loads(data)["schema_version"] == SCHEMA_VERSION


def test_every_message_carries_seq_stamp_and_version():
    for message in EXAMPLES:
        fields = json.loads(encode(message))
        assert {"seq", "stamp", "schema_version"} <= fields.keys()


def test_stamp_defaults_to_the_wall_clock():
    import time

    before = time.time_ns()
    message = Measurement(seq=0, t=0.0, theta_e=0.0, omega_m=0.0, i_dq=(0.0, 0.0))
    assert before <= message.stamp <= time.time_ns()


def test_decode_key_picks_the_model_of_the_channel():
    message = EXAMPLES[1]
    assert decode_key(drive_key("d1", "command"), encode(message)) == message
    with pytest.raises(DecodeError):
        decode_key(drive_key("d1", "measurement"), encode(message))


def test_non_finite_measurements_survive_so_the_runtime_can_reject_them():
    message = Measurement(seq=0, stamp=1, t=0.0, theta_e=math.nan, omega_m=math.inf, i_dq=(0.0, -math.inf))
    back = decode(encode(message), Measurement)
    assert math.isnan(back.theta_e) and back.omega_m == math.inf and back.i_dq[1] == -math.inf


@pytest.mark.parametrize("data", [
    b"not json",
    b'{"schema_version": 2, "seq": 0, "stamp": 0, "t": 0, "theta_e": 0, "omega_m": 0, "i_dq": [0, 0]}',
    b'{"schema_version": 1, "seq": -1, "stamp": 0, "t": 0, "theta_e": 0, "omega_m": 0, "i_dq": [0, 0]}',
    b'{"schema_version": 1, "seq": 0, "stamp": 0, "t": 0, "theta_e": 0, "omega_m": 0, "i_dq": [0]}',
    b'{"schema_version": 1, "seq": 0, "stamp": 0, "t": 0, "theta_e": 0, "omega_m": 0, "i_dq": [0, 0], '
    b'"x": 1}',
])
def test_bad_bytes_are_refused_with_a_clear_error(data):
    with pytest.raises(DecodeError, match="not a valid Measurement"):
        decode(data, Measurement)


def test_truth_arrays_must_have_one_entry_per_step():
    fields = json.loads(encode(_truth(3)))
    fields["tau_m"] = fields["tau_m"][:2]
    with pytest.raises(DecodeError, match="differ in length"):
        decode(json.dumps(fields), Truth)
