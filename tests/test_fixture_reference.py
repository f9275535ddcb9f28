"""The VN-100 reference driver against the simulated module over a pseudo-terminal."""


import pytest

from compass_eol.fixture.errors import DeviceIOError
from compass_eol.sim.faults import FaultSpec

from .helpers import compass, fixture_s_later, reference, wait_until

pytestmark = pytest.mark.sim


def _stream(sim, fixture_s, rate=100):
    """Stream both for ``fixture_s`` of fixture time; the reference samples."""
    ref, c = reference(sim), compass(sim)
    ref.open()
    c.open()
    ref.configure_sync()
    c.start_stream(rate)
    got, samples = [], []
    later = fixture_s_later(sim, fixture_s)

    def read():
        got.extend(ref.read_samples(0.2))
        samples.append(c.read_samples(0.2))
        return later()
    wait_until(read, f"{fixture_s} fixture s of streaming")
    c.stop_stream()                     # no more SYNC IN edges: no more sentences
    while True:                         # what was already on its way (the simulator sends in blocks)
        more = ref.read_samples(0.3)
        if not more:
            return ref, c, got
        got.extend(more)


def test_identity_registers_and_errors(sim_factory):
    sim = sim_factory()
    with reference(sim) as ref:
        assert ref.identify()["model"] == "VN-100T-SIM"
        assert ref.read_register(7) == ("40",)
        with pytest.raises(DeviceIOError, match=r"VNRRG,99: VectorNav error 8 \(InvalidRegister\)"):
            ref.read_register(99)
        with pytest.raises(DeviceIOError, match="InvalidParameter"):
            ref.write_register(7, 33)


def test_sync_counts_pair_reference_with_compass_samples(sim_factory):
    sim = sim_factory()
    ref, c, got = _stream(sim, 6.0)
    counts = [s.sync_count for s in got]
    assert counts[0] == 1 and counts == list(range(1, len(counts) + 1))
    assert len(got) > 500                               # 6 fixture s at 100 Hz
    truth = sim.attitude([0.0])[0][0]
    assert all(abs(((s.heading - truth + 180) % 360) - 180) < 0.5 for s in got[:10])
    assert ref.stats.bad_checksum == 0 and c.stats()["counter_gaps"] == 0
    ref.close()
    c.close()


def test_corruption_and_byte_loss_are_dropped_and_counted(sim_factory):
    sim = sim_factory()
    sim.inject(FaultSpec("corrupt", "reference", 0.05))
    sim.inject(FaultSpec("drop", "reference", 0.05))
    ref, c, got = _stream(sim, 10.0)
    counts = [s.sync_count for s in got]
    assert counts == sorted(counts) and len(set(counts)) == len(counts)   # nothing garbled got through
    lost = counts[-1] - len(counts)
    assert lost > 0
    assert ref.stats.bad_checksum + ref.stats.malformed >= 0.8 * lost
    assert sim.ref_link.corrupted + sim.ref_link.dropped == pytest.approx(lost, abs=3)
    ref.close()
    c.close()


def test_dropout_shows_as_a_gap_in_sync_counts(sim_factory):
    sim = sim_factory()
    ref, c = reference(sim), compass(sim)
    with ref, c:
        ref.configure_sync()
        c.start_stream(100)
        wait_until(fixture_s_later(sim, 0.5), "the streams to flow")
        sim.inject(FaultSpec("dropout", "reference", 1.0))
        got = []
        later = fixture_s_later(sim, 1.5)

        def read():
            got.extend(ref.read_samples(0.1))
            return later()
        wait_until(read, "1.5 fixture s of the reference stream")
        counts = [s.sync_count for s in got]
        gaps = [b - a for a, b in zip(counts, counts[1:], strict=False) if b - a > 1]
        assert len(gaps) == 1 and gaps[0] - 1 == pytest.approx(100, abs=1)  # 1 fixture s at 100 Hz missing
        c.stop_stream()


def test_disconnect_is_a_device_error_not_a_hang(sim_factory):
    sim = sim_factory()
    with reference(sim) as ref:
        ref.identify()
        sim.inject(FaultSpec("disconnect", "reference"))
        with pytest.raises(DeviceIOError, match="reference"):   # each call has its own timeout: no hang
            ref.read_samples(0.5)
            ref.identify()
