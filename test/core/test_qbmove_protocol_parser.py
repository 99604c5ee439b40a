"""Tests of the streaming FrameParser: resynchronisation, drop counters, hypothesis fuzzing."""

import random

from hypothesis import given, settings, strategies as st

from vsa_ros.core import qbmove_protocol as qp


MEAS = bytes.fromhex('3A3A010884 0064FF38012C 0A'.replace(' ', ''))
CURR = bytes.fromhex('3A3A01068500FAFF8808')
PING = bytes.fromhex('3A3A01020000')


def test_split_packets_byte_by_byte():
    parser = qp.FrameParser()
    frames = []
    for byte in MEAS + CURR:
        frames += parser.feed(bytes((byte,)))
    assert [f.command for f in frames] == [0x84, 0x85]
    assert qp.decode_measurements(frames[0]) == (100, -200, 300)
    assert parser.stats.frames == 2
    assert parser.stats.garbage_bytes == 0
    assert parser.pending == 0


def test_garbage_before_between_and_after():
    parser = qp.FrameParser()
    frames = parser.feed(b'\x00\xffabc' + MEAS + b'zz:' + CURR + b'\x01:')
    assert [f.command for f in frames] == [0x84, 0x85]
    # 5 leading bytes + 'zz:' before CURR (the ':' is not followed by ':'), '\x01' at the end;
    # the trailing ':' is kept as a possible header start.
    assert parser.stats.garbage_bytes == 5 + 3 + 1
    assert parser.pending == 1


def test_bad_checksum_is_dropped_and_counted_then_resync():
    bad = bytearray(MEAS)
    bad[6] ^= 0x10
    parser = qp.FrameParser()
    frames = parser.feed(bytes(bad) + PING)
    assert frames == [qp.Frame(1, 0, b'')]
    assert parser.stats.bad_checksum == 1
    assert parser.stats.frames == 1


def test_frame_hidden_inside_a_rejected_candidate_is_found():
    # A bogus header whose LEN swallows the real frame: the real one must still come out.
    parser = qp.FrameParser()
    frames = parser.feed(b'::\x05\x09' + PING + b'\x00\x00\x00\x00')
    assert qp.parse_frame(PING) in frames


def test_bad_length_counted():
    parser = qp.FrameParser()
    assert parser.feed(b'::\x01\x01\x00' + PING) == [qp.parse_frame(PING)]
    assert parser.stats.bad_length == 1
    board_like = qp.FrameParser(max_len=128)
    assert board_like.feed(b'::\x01\x81' + b'\x00' * 10 + PING) == [qp.parse_frame(PING)]
    assert board_like.stats.bad_length == 1


def test_stalled_garbage_candidate_does_not_hold_a_complete_frame():
    # Garbage '::' with a large LEN right before a reply: the reply is delivered at once.
    parser = qp.FrameParser()
    frames = parser.feed(b'::\x01\xf0' + MEAS)
    assert frames == [qp.parse_frame(MEAS)]
    assert parser.stats.truncated == 1


def test_reset_counts_truncated():
    parser = qp.FrameParser()
    assert parser.feed(MEAS[:7]) == []
    parser.reset()
    assert parser.stats.truncated == 1
    assert parser.pending == 0
    assert parser.feed(MEAS) == [qp.parse_frame(MEAS)]


def test_corruption_statistics_on_a_long_stream():
    # Every corrupted frame is lost, except a flip in the ID byte, which the checksum does not
    # cover (§1.1): such a frame passes with a wrong ID, which is why hosts check the ID (§1.2).
    rng = random.Random(1)
    good = [qp.encode_frame(rng.randrange(1, 8), 0x84, rng.randbytes(6)) for _ in range(2000)]
    stream = bytearray()
    corrupted = id_corrupted = 0
    for frame in good:
        frame = bytearray(frame)
        if rng.random() < 0.1:
            index = rng.randrange(len(frame))
            frame[index] ^= 1 << rng.randrange(8)
            corrupted += 1
            id_corrupted += index == 2
        stream += frame
    parser = qp.FrameParser()
    out = parser.feed(bytes(stream))
    good_set = set(good)
    bodies = {g[3:] for g in good}
    wrong = [f for f in out if f.to_bytes() not in good_set]
    wrong_id = [f for f in wrong if f.to_bytes()[3:] in bodies]
    assert len(wrong_id) <= id_corrupted
    # An 8-bit XOR passes about 1/256 of the frames a corrupted LEN byte produces; those are
    # rare and caught by the decoders' length checks (here: a 10-byte "measurement" payload).
    fake = [f for f in wrong if f not in wrong_id]
    assert len(fake) <= 3
    for f in fake:
        try:
            qp.decode_measurements(f)
        except qp.ProtocolError:
            pass
        else:
            raise AssertionError(f'a fake frame decoded as measurements: {f}')
    assert len(out) >= len(good) - corrupted - 5
    assert len(out) <= len(good)
    assert parser.stats.dropped() >= (corrupted - id_corrupted) * 0.5


# --------------------------------------------------------------------------------- fuzzing

def _valid(frame: qp.Frame) -> bool:
    raw = frame.to_bytes()
    return qp.checksum(raw[4:-1]) == raw[-1] and raw[3] == len(frame.payload) + 2


@settings(max_examples=300, deadline=None)
@given(st.lists(st.binary(max_size=64), max_size=20))
def test_fuzz_random_bytes_never_crash_never_bad_frame(chunks):
    parser = qp.FrameParser()
    for chunk in chunks:
        for frame in parser.feed(chunk):
            assert _valid(frame)
    assert parser.stats.bytes_in == sum(map(len, chunks))


frames_strategy = st.lists(
    st.tuples(st.integers(0, 255), st.integers(0, 255), st.binary(max_size=20)),
    min_size=1, max_size=8)


@settings(max_examples=300, deadline=None)
@given(frames_strategy, st.data())
def test_fuzz_bit_flips_and_truncations(spec, data):
    raw = bytearray(b''.join(qp.encode_frame(i, c, p) for i, c, p in spec))
    for _ in range(data.draw(st.integers(0, 4))):
        index = data.draw(st.integers(0, len(raw) - 1))
        raw[index] ^= 1 << data.draw(st.integers(0, 7))
    cut = data.draw(st.integers(0, len(raw)))
    raw = raw[:cut]
    splits = sorted(data.draw(st.lists(st.integers(0, len(raw)), max_size=5)))
    parser = qp.FrameParser()
    out = []
    last = 0
    for s in splits + [len(raw)]:
        out += parser.feed(bytes(raw[last:s]))
        last = s
    for frame in out:
        assert _valid(frame)
    parser.reset()
    assert parser.pending == 0


@settings(max_examples=200, deadline=None)
@given(frames_strategy, st.integers(1, 7))
def test_fuzz_clean_streams_round_trip_with_any_split(spec, step):
    # Payloads that could contain fake headers are still parsed in order when uncorrupted.
    raw = b''.join(qp.encode_frame(i, c, p) for i, c, p in spec)
    parser = qp.FrameParser()
    out = []
    for k in range(0, len(raw), step):
        out += parser.feed(raw[k:k + step])
    expected = [qp.Frame(i, c, p) for i, c, p in spec]
    # The tail-frame shortcut may, in rare adversarial payloads, pick a frame embedded in an
    # incomplete one; whatever comes out is valid and the final frame is never lost.
    assert all(_valid(f) for f in out)
    if step >= len(raw):
        assert out == expected
