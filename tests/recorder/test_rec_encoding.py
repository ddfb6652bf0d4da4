"""The cycle record's ros2msg + CDR encoding is what the standard decoder reads, field by field."""

from __future__ import annotations

import io

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import Writer
from mcap_ros2.decoder import DecoderFactory

from hilctl.recorder.record import (
    CDR_LE_HEADER,
    can_dtype,
    can_layout,
    cycle_dtype,
    cycle_layout,
    field_packer,
    record_buffer,
    ros2msg_schema,
)
from tests.recorder.helpers import random_records

FIELDS = [
    "t_ns",
    "cycle",
    "t_s",
    "q",
    "q_filt",
    "xhat",
    "q_d",
    "qdot_d",
    "e",
    "r",
    "chi",
    "tau_cmd",
    "tau_applied",
    "tau_meas",
    "q_true",
    "qdot_true",
    "nn_norm",
    "lateness_s",
    "compute_s",
    "overrun",
    "watchdog_flags",
    "drive_state",
    "wall_ns",
    "sync_s",
    "advance_s",
    "collect_s",
    "write_s",
    "record_s",
]


def test_dtype_fields_in_contract_order() -> None:
    dt = cycle_dtype(3)
    assert list(dt.names or ()) == FIELDS
    assert dt["xhat"].shape == (9,)
    assert dt["drive_state"].shape == (3,) and dt["drive_state"].base == np.uint8
    assert dt["watchdog_flags"].base == np.dtype("<u4")
    with pytest.raises(ValueError, match="n_joints"):
        cycle_dtype(0)


def test_schema_lists_fixed_arrays() -> None:
    text = ros2msg_schema(cycle_dtype(2))
    assert "float64[2] q\n" in text and "float64[6] xhat\n" in text
    assert "uint8[2] drive_state\n" in text and text.startswith("int64 t_ns\nuint64 cycle\n")


def _decode_with_standard_decoder(layout, recs: np.ndarray) -> list:
    buf = io.BytesIO()
    w = Writer(buf)
    w.start()
    sid = w.register_schema(layout.schema_name, SchemaEncoding.ROS2, layout.schema_text.encode())
    ch = w.register_channel("/x", MessageEncoding.CDR, sid)
    for rec in recs:
        w.add_message(ch, log_time=int(rec["t_ns"]), data=layout.encode(rec), publish_time=0)
    w.finish()
    buf.seek(0)
    reader = make_reader(buf, decoder_factories=[DecoderFactory()])
    return [d for _, _, _, d in reader.iter_decoded_messages()]


@pytest.mark.parametrize("n_joints", [1, 2, 7])
def test_standard_ros2_decoder_reads_every_field(n_joints: int) -> None:
    layout = cycle_layout(n_joints)
    recs = random_records(n_joints, 20, seed=n_joints)
    decoded = _decode_with_standard_decoder(layout, recs)
    assert len(decoded) == 20
    for rec, msg in zip(recs, decoded):
        for name in FIELDS:
            got = getattr(msg, name)
            if name == "drive_state":  # uint8[] decodes as bytes
                got = list(got)
            np.testing.assert_array_equal(np.asarray(got, dtype=rec[name].dtype), rec[name], err_msg=name)


def test_can_frame_decodes() -> None:
    frames = np.zeros(3, can_dtype())
    frames["t_ns"] = [1, 2, 3]
    frames["arbitration_id"] = [0x181, 0x201, 0x1FFFFFFF]
    frames["length"] = [8, 2, 64]
    frames["data"][0, :8] = np.arange(8)
    frames["is_extended"][2] = 1
    decoded = _decode_with_standard_decoder(can_layout(), frames)
    assert [m.arbitration_id for m in decoded] == [0x181, 0x201, 0x1FFFFFFF]
    assert decoded[0].data[:8] == bytes(range(8)) and decoded[2].is_extended == 1


def test_encode_many_equals_encode_and_bulk_decode_inverts() -> None:
    layout = cycle_layout(2)
    recs = random_records(2, 50)
    many = layout.encode_many(recs)
    assert many == [layout.encode(r) for r in recs]
    assert all(p[:4] == CDR_LE_HEADER and len(p) == layout.payload_size for p in many)
    back = layout.decode_many(b"".join(many), len(many))
    assert back.dtype == recs.dtype
    for name in FIELDS:
        np.testing.assert_array_equal(back[name], recs[name], err_msg=name)
    with pytest.raises(ValueError, match="encapsulation"):
        layout.decode_many(b"\x00\x00" + many[0][2:], 1)


def test_record_buffer_defaults_and_fills_in_place() -> None:
    buf = record_buffer(2)
    assert buf.shape == () and np.isnan(buf["q_true"]).all() and buf["cycle"] == 0
    view = buf["tau_cmd"]
    buf["tau_cmd"] = [1.0, 2.0]
    assert view.tolist() == [1.0, 2.0]  # same memory: no reallocation


def test_field_packer_writes_the_fields_it_names() -> None:
    """One ``pack_into`` fills a run of scalar and array fields, padding left alone."""
    buf = record_buffer(3)
    at, layout = field_packer(buf.dtype, "nn_norm", "record_s")
    layout.pack_into(buf, at, 1.5, 2.5, 3.5, 1, 0x1234, 4, 5, 6, 77, 0.1, 0.2, 0.3, 0.4, 0.5)
    assert buf["nn_norm"] == 1.5 and buf["lateness_s"] == 2.5 and buf["compute_s"] == 3.5
    assert buf["overrun"] == 1 and buf["watchdog_flags"] == 0x1234 and buf["drive_state"].tolist() == [4, 5, 6]
    sections = [float(buf[k]) for k in ("sync_s", "advance_s", "collect_s", "write_s", "record_s")]
    assert buf["wall_ns"] == 77 and sections == [0.1, 0.2, 0.3, 0.4, 0.5]
    assert np.isnan(buf["qdot_true"]).all()  # the field before the run is untouched
