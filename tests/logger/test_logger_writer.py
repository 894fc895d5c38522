"""McapSessionWriter / McapSessionReader, checked against the independent ``mcap`` package reader."""

from __future__ import annotations

import json

import pytest
from mcap.reader import make_reader

from services.bus import Measurement, Status, drive_key, encode
from services.bus.schemas import DEFAULT_FOLDER
from services.logger import McapSessionReader, McapSessionWriter
from tests.bus.test_bus_codec import EXAMPLES

MEASUREMENT = drive_key("d1", "measurement")
STATUS = drive_key("d1", "status")
TOPICS = [drive_key("d1", c) for c in ("measurement", "command", "status", "truth")]


def _measurement(seq: int) -> Measurement:
    return Measurement(seq=seq, stamp=1_000 + seq, t=seq * 1e-4, theta_e=0.01 * seq, omega_m=100.0,
                       i_dq=(0.0, 1.0))


def test_every_message_type_round_trips(tmp_path):
    path = tmp_path / "s.mcap"
    with McapSessionWriter(path) as writer:
        for topic, message in zip(TOPICS, EXAMPLES, strict=True):
            writer.write(topic, message, log_time=5)
    logged = list(McapSessionReader(path).messages())
    assert [(m.topic, m.message, m.log_time) for m in logged] == [(t, m, 5) for t, m in zip(TOPICS, EXAMPLES,
                                                                                        strict=True)]


def test_channels_are_what_foxglove_opens(tmp_path):
    path = tmp_path / "s.mcap"
    with McapSessionWriter(path, chunk_bytes=2_000) as writer:
        for seq in range(500):
            writer.write(MEASUREMENT, _measurement(seq))
        writer.write(STATUS, Status(seq=0, node="runtime", state="ok"))
    with path.open("rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        summary = reader.get_summary()
        assert summary.statistics.message_count == 501
        assert {c.topic: c.message_encoding for c in summary.channels.values()} == {
            MEASUREMENT: "json", STATUS: "json"}
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            assert schema.encoding == "jsonschema"
            channel_name = channel.topic.rsplit("/", 1)[1]
            assert schema.data.decode() == (DEFAULT_FOLDER / f"{channel_name}.json").read_text()
        assert len(summary.chunk_indexes) > 1
        assert {index.compression for index in summary.chunk_indexes} == {"zstd"}
        # The crc-checked stream of messages, in order, is what was written.
        seqs = [json.loads(record.data)["seq"] for _, _, record in reader.iter_messages(topics=[MEASUREMENT])]
    assert seqs == list(range(500))


def test_received_bytes_are_kept_verbatim_and_invalid_ones_counted(tmp_path):
    path = tmp_path / "s.mcap"
    data = encode(_measurement(0)).replace(b'"t":0.0', b'"t":0.00')
    with McapSessionWriter(path) as writer:
        assert writer.write_received(MEASUREMENT, data) is not None
        assert writer.write_received(MEASUREMENT, b"{broken") is None
        assert writer.write_received("empc/elsewhere", data) is None
        assert writer.write_received(STATUS, data) is None
    assert writer.invalid_count == 3
    with path.open("rb") as stream:
        records = [record.data for _, _, record in make_reader(stream).iter_messages()]
    assert records == [data]


def test_sequence_gaps_are_counted_per_topic_and_stored(tmp_path):
    path = tmp_path / "s.mcap"
    with McapSessionWriter(path) as writer:
        for seq in [0, 1, 2, 5, 6, 6, 9]:
            writer.write(MEASUREMENT, _measurement(seq))
        for seq in range(3):
            writer.write(STATUS, Status(seq=seq, node="emulator", state="ok"))
    expected = {
        MEASUREMENT: {"received": 7, "gaps": 2, "missing": 4, "duplicates": 1, "restarts": 0},
        f"{STATUS}#emulator": {"received": 3, "gaps": 0, "missing": 0, "duplicates": 0, "restarts": 0},
    }
    assert writer.sequences.summary() == expected
    reader = McapSessionReader(path)
    assert reader.recorded_gaps() == expected
    assert reader.sequence_gaps() == expected


def test_rotation_by_size_splits_one_session_into_valid_files(tmp_path):
    count = 20_000
    with McapSessionWriter(tmp_path / "s.mcap", rotate_bytes=40_000, chunk_bytes=16_000) as writer:
        for seq in range(count):
            writer.write(MEASUREMENT, _measurement(seq))
    paths = writer.paths
    assert len(paths) > 3
    assert [p.name for p in paths] == [f"s-{k:04d}.mcap" for k in range(len(paths))]
    assert not (tmp_path / "s.mcap").exists()
    # A file passes the limit by at most one compressed chunk plus its summary.
    assert all(p.stat().st_size < 40_000 + 16_000 for p in paths)
    reader = McapSessionReader(paths)
    assert [m.message.seq for m in reader.messages()] == list(range(count))
    assert reader.topic_counts() == {MEASUREMENT: count}
    assert reader.recorded_gaps()[MEASUREMENT]["received"] == count
    assert reader.recorded_gaps()[MEASUREMENT]["missing"] == 0


def test_rotation_by_time(tmp_path):
    clock = [0.0]
    with McapSessionWriter(tmp_path / "s.mcap", rotate_s=10.0, clock=lambda: clock[0]) as writer:
        for seq in range(30):
            writer.write(MEASUREMENT, _measurement(seq))
            clock[0] += 1.0
            writer.tick()
    assert len(writer.paths) == 3
    counts = [McapSessionReader(p).topic_counts()[MEASUREMENT] for p in writer.paths]
    assert counts == [10, 10, 10]


def test_a_partly_filled_chunk_reaches_disk_after_flush_s(tmp_path):
    clock = [0.0]
    path = tmp_path / "s.mcap"
    writer = McapSessionWriter(path, flush_s=1.0, clock=lambda: clock[0])
    try:
        writer.write(MEASUREMENT, _measurement(0))
        size = path.stat().st_size
        writer.tick()
        assert path.stat().st_size == size
        clock[0] = 1.5
        writer.tick()
        assert path.stat().st_size > size
    finally:
        writer.close()


@pytest.mark.parametrize("kwargs", [{"rotate_bytes": 0}, {"rotate_s": -1.0}, {"flush_s": 0.0}])
def test_bad_limits_are_refused(tmp_path, kwargs):
    with pytest.raises(ValueError, match="must be positive"):
        McapSessionWriter(tmp_path / "s.mcap", **kwargs)


def test_a_closed_writer_refuses_messages(tmp_path):
    writer = McapSessionWriter(tmp_path / "s.mcap")
    writer.close()
    with pytest.raises(ValueError, match="closed"):
        writer.write(MEASUREMENT, _measurement(0))


def test_session_metadata_is_in_every_file(tmp_path):
    with McapSessionWriter(tmp_path / "s.mcap", rotate_bytes=20_000, chunk_bytes=8_000,
                           metadata={"config": '{"speed_rpm": 2000}'}) as writer:
        for seq in range(5_000):
            writer.write(MEASUREMENT, _measurement(seq))
    assert len(writer.paths) > 1
    for path in writer.paths:
        assert McapSessionReader(path).session_metadata() == {"config": '{"speed_rpm": 2000}'}
    with McapSessionWriter(tmp_path / "bare.mcap") as writer:
        writer.write(MEASUREMENT, _measurement(0))
    assert McapSessionReader(tmp_path / "bare.mcap").session_metadata() == {}
