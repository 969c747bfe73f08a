"""The tile store: atomic checksummed tile files, key checks, damage detection, streamed reads."""

import io
import json

import numpy as np
import pytest

from dpwarp.grid import tiles
from dpwarp.tilestore import CorruptTile, StoreError, TileStore, key_hash

KEY = {"map": "test", "params": {"res": 40, "t_max": 1.5}}


def fake_tile(t, seed=0):
    """Deterministic arrays for tile ``t``: values with NaNs, status codes."""
    rng = np.random.default_rng(1000 * seed + t.index)
    v = rng.normal(size=(t.rows, t.cols)) + t.index
    v[rng.random(v.shape) < 0.3] = np.nan
    s = rng.integers(0, 5, size=v.shape).astype(np.int32)
    return v, s


def fill(store, seed=0, skip=()):
    for t in store.tiles:
        if t.index not in skip:
            v, s = fake_tile(t, seed)
            store.save(t, v, s, steps=10 + t.index, device="cpu")


def full_map(res, ts, seed=0):
    v = np.full((res, res), np.nan)
    s = np.zeros((res, res), np.int32)
    for t in tiles(res, ts):
        rs, cs = t.slices
        v[rs, cs], s[rs, cs] = fake_tile(t, seed)
    return v, s


def test_save_load_roundtrip_and_stats(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        assert len(st.tiles) == 9 and len(st.missing()) == 9
        fill(st)
        assert st.complete
        for t in st.tiles:
            v, s, steps = st.load(t.index)
            v0, s0 = fake_tile(t)
            np.testing.assert_array_equal(v, v0)
            np.testing.assert_array_equal(s, s0)
            assert s.dtype == np.int32 and steps == 10 + t.index
        ref_v, ref_s = full_map(40, 16)
        stats = st.stats()
        fin = ref_v[np.isfinite(ref_v)]
        assert stats.finite_min == fin.min() and stats.finite_max == fin.max() and stats.finite_count == fin.size
        assert stats.status_counts == {c: int((ref_s == c).sum()) for c in range(5)}
        assert stats.steps == sum(10 + i for i in range(9)) and stats.tiles_done == 9
    m = json.loads((tmp_path / "m.tiles" / "manifest.json").read_text())
    assert m["key"] == KEY and m["key_sha256"] == key_hash(KEY) and m["tile_size"] == 16 and m["n_tiles"] == 9


def test_wide_status_codes_are_kept(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 4, tile_size=4) as st:
        t = st.tiles[0]
        s = np.arange(16, dtype=np.int32).reshape(4, 4) * 1000  # does not fit int8
        st.save(t, np.zeros((4, 4)), s, 1)
        np.testing.assert_array_equal(st.load(0)[1], s)


def test_reopen_resumes_and_keeps_tiling(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st, skip={2, 5})
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=None, default_tile_size=128) as st:
        assert st.tile_size == 16  # the folder's tiling, not the default
        assert [t.index for t in st.missing()] == [2, 5]


def test_other_parameters_refused_or_forced(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st)
    other = {"map": "test", "params": {"res": 40, "t_max": 2.5}}
    with pytest.raises(StoreError) as e:
        TileStore.open(tmp_path / "m.tiles", other, 40, tile_size=16)
    assert e.value.option == "--out" and "t_max" in e.value.message and "--force" in e.value.message
    assert len(list((tmp_path / "m.tiles" / "tiles").iterdir())) == 9  # nothing touched
    with pytest.raises(StoreError) as e:
        TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=8)
    assert e.value.option == "--tile"
    with TileStore.open(tmp_path / "m.tiles", other, 40, tile_size=8, force=True) as st:
        assert st.tile_size == 8 and len(st.missing()) == 25
        assert list((tmp_path / "m.tiles" / "tiles").iterdir()) == []
    assert json.loads((tmp_path / "m.tiles" / "manifest.json").read_text())["key"] == other


def test_lock_refuses_a_second_user(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16):
        with pytest.raises(StoreError) as e:
            TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16)
        assert "in use" in e.value.message
    TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16).close()  # released


def test_foreign_folder_refused(tmp_path):
    (tmp_path / "m.tiles").mkdir()
    (tmp_path / "m.tiles" / "holiday.jpg").write_bytes(b"x")
    with pytest.raises(StoreError) as e:
        TileStore.open(tmp_path / "m.tiles", KEY, 40)
    assert "not a dpwarp tile folder" in e.value.message
    assert (tmp_path / "m.tiles" / "holiday.jpg").exists()


def _damage(path, offset, mode):
    b = bytearray(path.read_bytes())
    if mode == "truncate":
        b = b[:offset]
    else:
        b[offset] ^= 0x40
    path.write_bytes(bytes(b))


@pytest.mark.parametrize("mode, where", [("truncate", "payload"), ("truncate", "header"), ("flip", "header")])
def test_damage_found_when_opening(tmp_path, mode, where):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st)
        rec = st.record(4)
        path = st.path(4)
    _damage(path, rec.payload_offset + 100 if where == "payload" else 50, mode)
    msgs = []
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, log=msgs.append) as st:
        assert [t.index for t in st.missing()] == [4]
        assert not path.exists() and any("damaged" in m for m in msgs)


def test_payload_bit_flip_found_when_read(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st)
        # a flipped bit in the payload keeps sizes and header intact: only the checksum tells
        _damage(st.path(7), st.record(7).payload_offset + 8 * 5, "flip")
        with pytest.raises(CorruptTile) as e:
            for _ in st.iter_slabs(max_bytes=1):
                pass
        assert e.value.index == 7 and [t.index for t in st.missing()] == [7]
        fill(st, skip=set(range(9)) - {7})
        rec = st.record(3)
        _damage(st.path(3), rec.payload_offset + rec.values_bytes + 2, "flip")  # a status byte
        with pytest.raises(CorruptTile):
            st.load(3)
        assert not st.path(3).exists()


def test_tile_of_another_run_is_rejected(tmp_path):
    with TileStore.open(tmp_path / "a.tiles", KEY, 40, tile_size=16) as st:
        fill(st)
        stray = st.path(1).read_bytes()
    other = dict(KEY, map="other")
    with TileStore.open(tmp_path / "b.tiles", other, 40, tile_size=16) as st:
        st.path(1).write_bytes(stray)
    with TileStore.open(tmp_path / "b.tiles", other, 40, tile_size=16) as st:
        assert 1 in {t.index for t in st.missing()} and st.n_done == 0


def test_leftover_temporaries_removed(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st, skip={0})
    tmp = tmp_path / "m.tiles" / "tiles" / ".000000.tile.abc123.tmp"
    tmp.write_bytes(b"half a tile")
    with TileStore.open(tmp_path / "m.tiles", KEY, 40) as st:
        assert not tmp.exists() and [t.index for t in st.missing()] == [0]


def test_killed_while_writing_the_first_manifest(tmp_path):
    """A run killed while it wrote its first manifest leaves only the lock and a temporary of
    the manifest: the folder is still this program's, and the next run starts it afresh."""
    folder = tmp_path / "m.tiles"
    folder.mkdir()
    (folder / "lock").write_bytes(b"")
    tmp = folder / ".manifest.json.dpw-tile-999999-17704a8f.tmp"
    tmp.write_bytes(b'{"format": ')
    with TileStore.open(folder, KEY, 40, tile_size=16) as st:
        assert len(st.missing()) == len(st.tiles)
    assert not tmp.exists() and (folder / "manifest.json").is_file()
    # a temporary of another name is not this program's
    (folder / ".notes.txt.tmp").write_bytes(b"x")
    (folder / "manifest.json").unlink()
    with pytest.raises(StoreError) as e:
        TileStore.open(folder, KEY, 40)
    assert "not a dpwarp tile folder" in e.value.message


@pytest.mark.parametrize("max_bytes", [1, 40 * 8 * 3, 1 << 20])
def test_iter_slabs_streams_the_whole_map(tmp_path, max_bytes):
    res, ts = 40, 16
    with TileStore.open(tmp_path / "m.tiles", KEY, res, tile_size=ts) as st:
        fill(st)
        ref_v, ref_s = full_map(res, ts)
        rows = 0
        for r0, v, s in st.iter_slabs(max_bytes=max_bytes):
            assert r0 == rows and v.shape[1] == res and v.nbytes <= max(max_bytes, res * 8)
            np.testing.assert_array_equal(v, ref_v[r0 : r0 + v.shape[0]])
            np.testing.assert_array_equal(s, ref_s[r0 : r0 + v.shape[0]])
            rows += v.shape[0]
        assert rows == res


def test_incomplete_store_cannot_be_streamed(tmp_path):
    with TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16) as st:
        fill(st, skip={8})
        with pytest.raises(RuntimeError):
            next(st.iter_slabs())


def test_remove_deletes_the_folder(tmp_path):
    st = TileStore.open(tmp_path / "m.tiles", KEY, 40, tile_size=16)
    fill(st)
    st.remove()
    assert list(tmp_path.iterdir()) == []


def test_npy_header_matches_numpy_save():
    """The streamed .npy header is numpy's own (what pyramid.assemble writes first)."""
    a = np.zeros((37, 37))
    b = io.BytesIO()
    np.save(b, a)
    h = io.BytesIO()
    np.lib.format.write_array_header_1_0(h, {"descr": "<f8", "fortran_order": False, "shape": (37, 37)})
    assert b.getvalue()[: len(h.getvalue())] == h.getvalue() and len(b.getvalue()) == len(h.getvalue()) + a.nbytes
