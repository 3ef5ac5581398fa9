"""The dataset file: round trip, versions, damaged and foreign files, atomic writes, the cache."""

import json
import struct
import zipfile

import numpy as np
import pytest

from plumetrace.errors import PlumetraceError
from plumetrace.files import atomic_write
from plumetrace.scenarios import GeneratorConfig, GridConfig, default_dataset, generate, load, save
from plumetrace.scenarios import dataset as dataset_module
from plumetrace.scenarios.dataset import FORMAT_VERSION

CONFIG = GeneratorConfig(
    grid=GridConfig(5, 4, 3, cell_size=1.5),
    n_maps=6,
    n_train=2,
    n_sources=2,
    scheme="briggs_urban",
    wind_direction=20.0,
    seed=7,
)
ARRAYS = ("fields", "cells", "emission_rates", "wind_speeds", "stabilities")


@pytest.fixture(scope="module")
def dataset():
    return generate(CONFIG)


@pytest.fixture
def saved(dataset, tmp_path):
    return save(dataset, tmp_path / "maps.npz")


def rewrite(path, out, metadata_changes=None, array_changes=None, drop=()):
    """Copy a dataset file with some metadata or arrays changed (the checksum is kept)."""
    with np.load(path) as data:
        contents = {k: data[k] for k in data.files}
    metadata = json.loads(str(contents["metadata"])) | (metadata_changes or {})
    contents["metadata"] = np.array(json.dumps(metadata))
    contents |= array_changes or {}
    for name in drop:
        contents.pop(name)
    np.savez_compressed(out, **contents)
    return out


def test_round_trip_is_exact(dataset, saved):
    back = load(saved)
    assert back.config == dataset.config
    for name in ARRAYS:
        a, b = getattr(back, name), getattr(dataset, name)
        assert a.dtype == b.dtype and np.array_equal(a, b)
    assert back.sources(3) == dataset.sources(3)
    assert list(back.split_ids("train")) == [0, 1]


def test_file_holds_version_generator_settings_and_checksum(dataset, saved):
    with np.load(saved) as data:
        metadata = json.loads(str(data["metadata"]))
        assert set(data.files) == {"metadata", *ARRAYS}
    assert metadata["format"] == "plumetrace-maps" and metadata["version"] == FORMAT_VERSION
    assert GeneratorConfig.from_dict(metadata["generator"]) == dataset.config
    assert metadata["checksum"] == dataset.checksum()


def test_deep_tails_survive_the_file(tmp_path):
    ds = generate(GeneratorConfig(n_maps=4, n_train=2))
    tiny = ds.fields[(ds.fields > 0) & (ds.fields < 1e-100)]
    assert tiny.size > 0  # the default maps do carry readings far down the tails
    np.testing.assert_array_equal(load(save(ds, tmp_path / "d.npz")).fields, ds.fields)


@pytest.mark.parametrize("version", [0, 2, "1", None])
def test_other_versions_are_refused(saved, tmp_path, version):
    other = rewrite(saved, tmp_path / "other.npz", {"version": version})
    with pytest.raises(PlumetraceError, match=rf"format version {version!r}.*reads version 1"):
        load(other)


def test_changed_content_is_refused_by_the_checksum(saved, dataset, tmp_path):
    fields = dataset.fields.copy()
    fields[1, 2, 2, 1] *= 1.0 + 1e-15
    with pytest.raises(PlumetraceError, match="checksum mismatch"):
        load(rewrite(saved, tmp_path / "x.npz", array_changes={"fields": fields}))


@pytest.mark.parametrize("keep", [0, 10, 100, 0.5, 0.9, -1])
def test_truncated_files_are_refused(saved, tmp_path, keep):
    raw = saved.read_bytes()
    n = int(keep * len(raw)) if isinstance(keep, float) else (len(raw) - 1 if keep == -1 else keep)
    cut = tmp_path / "cut.npz"
    cut.write_bytes(raw[:n])
    with pytest.raises(PlumetraceError, match="damaged or not a plumetrace dataset"):
        load(cut)


def test_flipped_bytes_in_the_maps_are_refused(saved, tmp_path):
    raw = saved.read_bytes()
    info = zipfile.ZipFile(saved).getinfo("fields.npy")
    name_len, extra_len = struct.unpack("<HH", raw[info.header_offset + 26 : info.header_offset + 30])
    start = info.header_offset + 30 + name_len + extra_len  # the compressed payload
    for offset in (0, info.compress_size // 3, info.compress_size // 2):
        damaged = bytearray(raw)
        damaged[start + offset] ^= 0x5A
        bad = tmp_path / "flipped.npz"
        bad.write_bytes(bytes(damaged))
        with pytest.raises(PlumetraceError, match="damaged"):
            load(bad)


def test_any_flipped_byte_is_refused_or_harmless(saved, dataset, tmp_path):
    """Flip bytes all over the file: either a clear PlumetraceError, or (a byte zip ignores,
    like a timestamp) exactly the original maps. Never another exception, never other maps."""
    raw = saved.read_bytes()
    positions = np.random.default_rng(0).choice(len(raw), size=min(200, len(raw)), replace=False)
    refused = 0
    for pos in positions:
        damaged = bytearray(raw)
        damaged[pos] ^= 0xFF
        bad = tmp_path / "flip.npz"
        bad.write_bytes(bytes(damaged))
        try:
            back = load(bad)
        except PlumetraceError:
            refused += 1
            continue
        assert back.checksum() == dataset.checksum() and back.config == dataset.config
    assert refused > len(positions) // 2


@pytest.mark.parametrize("content", [b"", b"hello, world\n", b"PK\x03\x04garbage", b"\x93NUMPY\x01\x00"])
def test_non_dataset_bytes_are_refused(tmp_path, content):
    path = tmp_path / "not.npz"
    path.write_bytes(content)
    with pytest.raises(PlumetraceError, match="not.npz.*damaged or not a plumetrace dataset"):
        load(path)


def test_other_numpy_files_are_refused(saved, tmp_path):
    np.save(tmp_path / "a.npy", np.arange(4))
    np.savez(tmp_path / "b.npz", x=np.arange(4))
    np.savez(tmp_path / "c.npz", metadata=np.array(json.dumps({"format": "other"})), **{n: np.zeros(1) for n in ARRAYS})
    np.savez(tmp_path / "d.npz", metadata=np.array("[1, 2]"), **{n: np.zeros(1) for n in ARRAYS})
    for name in ("a.npy", "b.npz"):
        with pytest.raises(PlumetraceError, match="damaged or not a plumetrace dataset"):
            load(tmp_path / name)
    for name in ("c.npz", "d.npz"):
        with pytest.raises(PlumetraceError, match="not a plumetrace map dataset"):
            load(tmp_path / name)
    with pytest.raises(PlumetraceError, match="damaged or not a plumetrace dataset"):
        load(rewrite(saved, tmp_path / "e.npz", drop=("cells",)))


def test_bad_generator_settings_or_shapes_are_refused(saved, dataset, tmp_path):
    bad = rewrite(saved, tmp_path / "g.npz", {"generator": {**dataset.config.to_dict(), "colour": "red"}})
    with pytest.raises(PlumetraceError, match="bad generator settings.*colour"):
        load(bad)
    bad = rewrite(saved, tmp_path / "h.npz", {"generator": {**dataset.config.to_dict(), "scheme": "x"}})
    with pytest.raises(PlumetraceError, match="bad generator settings.*'x'"):
        load(bad)
    # arrays that disagree with the settings, with a matching checksum
    shifted = dataset.subset(range(5))
    path = save(shifted, tmp_path / "i.npz")
    wrong = rewrite(path, tmp_path / "j.npz", {"generator": dataset.config.to_dict()})
    with pytest.raises(PlumetraceError, match="inconsistent: fields has shape"):
        load(wrong)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(PlumetraceError, match="nope.npz.*does not exist"):
        load(tmp_path / "nope.npz")
    with pytest.raises(PlumetraceError, match="does not exist"):
        load(tmp_path)


def test_atomic_write_leaves_nothing_half_written(tmp_path):
    target = tmp_path / "sub" / "out.bin"

    def fails(tmp):
        with open(tmp, "wb") as f:
            f.write(b"half")
        raise RuntimeError("disk on fire")

    with pytest.raises(RuntimeError):
        atomic_write(target, fails)
    assert list(target.parent.iterdir()) == []
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError):
        atomic_write(target, fails)
    assert target.read_bytes() == b"old" and len(list(target.parent.iterdir())) == 1


def test_atomic_write_to_unwritable_places_is_a_plumetrace_error(tmp_path, dataset):
    (tmp_path / "adir").mkdir()
    with pytest.raises(PlumetraceError, match="adir.*is a directory"):
        save(dataset, tmp_path / "adir")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(PlumetraceError, match="cannot write"):
        save(dataset, tmp_path / "afile" / "maps.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["adir", "afile"]


def test_default_dataset_is_cached_and_a_damaged_cache_regenerates(tmp_path, monkeypatch):
    monkeypatch.setenv("PLUMETRACE_CACHE", str(tmp_path))
    first = default_dataset()
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1 and first.n_maps == 40
    files[0].write_bytes(b"broken")
    again = default_dataset()
    assert again.checksum() == first.checksum()
    assert load(files[0]).checksum() == first.checksum()
    assert dataset_module.cache_dir() == tmp_path
