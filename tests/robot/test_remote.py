"""The G1 wireless remote decoder and its default mapping, on constructed bytes."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from ddc.robot.remote import BUTTONS, RemoteMapper, decode_remote, encode_remote


def test_decoder_reads_the_published_layout() -> None:
    # built by hand from the layout: header, u16 buttons (start = bit 2, B = bit 9), 5 floats, padding
    raw = b"\xfe\xef" + struct.pack("<H", (1 << 2) | (1 << 9)) + struct.pack("<5f", 0.5, -0.25, 1.0, 0.75, -1.0)
    raw += bytes(16)
    st = decode_remote(np.frombuffer(raw, np.uint8))
    assert st.buttons == {"start", "B"}
    assert (st.lx, st.rx, st.ry, st.l2, st.ly) == (0.5, -0.25, 1.0, 0.75, -1.0)
    assert decode_remote(bytes(40)).buttons == frozenset()  # no remote paired


@pytest.mark.parametrize("bit", range(16))
def test_every_button_bit(bit: int) -> None:
    raw = bytes(2) + struct.pack("<H", 1 << bit) + bytes(36)
    assert decode_remote(raw).buttons == {BUTTONS[bit]}
    assert encode_remote([BUTTONS[bit]]) == raw


def test_bad_remote_bytes_are_refused() -> None:
    with pytest.raises(ValueError, match="40 bytes"):
        decode_remote(bytes(39))
    with pytest.raises(ValueError, match="not finite"):
        decode_remote(bytes(4) + struct.pack("<f", float("nan")) + bytes(32))
    with pytest.raises(ValueError, match="unknown remote buttons"):
        encode_remote(["Z"])


def test_default_mapping_fires_once_per_press_and_estop_wins() -> None:
    m = RemoteMapper()
    seq = [(), ("start",), ("start",), (), ("select",), ("L1",), ("L1", "A"), ("L1", "A"), ("start", "B"), ()]
    actions = [m(decode_remote(encode_remote(b))) for b in seq]
    assert actions == [None, "start", None, None, "stop", None, "damp", None, "estop", None]
    # holding L2 and then pressing B is still the e-stop
    m2 = RemoteMapper()
    assert m2(decode_remote(encode_remote(["L2"]))) is None
    assert m2(decode_remote(encode_remote(["L2", "B"]))) == "estop"
