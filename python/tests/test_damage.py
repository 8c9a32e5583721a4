"""Damaged shards: whole objects first, then a clear exception naming the file; never garbage."""

from __future__ import annotations

import numpy as np
import pytest

import uop_dataset as ud


def chunk_ends(path):
    """End offsets of the chunks of an indexed shard, in file order."""
    return [c.chunk_start_offset + c.chunk_length for c in ud.Shard(path)._index.chunks]


def read_until_error(shard, error):
    got = []
    with pytest.raises(error) as e:
        for o in shard:
            got.append(o)
    return got, e.value


def same(a, b):
    return (a.object_id == b.object_id and np.array_equal(a.surface.points, b.surface.points)
            and all(np.array_equal(x.points, y.points) and np.array_equal(x.instance, y.instance)
                    for x, y in zip(a.views, b.views)) and len(a.views) == len(b.views))


def test_truncated_shard_gives_the_whole_objects_then_an_error_naming_the_file(
        label_shard, tmp_path):
    data = label_shard.read_bytes()
    originals = list(ud.Shard(label_shard))
    ends = chunk_ends(label_shard)
    # Chunk 0 holds schemas and channels; then two chunks (annotation, rest) per object.
    assert len(ends) == 1 + 2 * len(originals)
    cuts = {ends[2 * k + 2]: k + 1 for k in range(len(originals))}   # right after object k
    cuts.update({ends[2 * k + 2] - 1: k for k in range(len(originals))})  # one byte short
    cuts.update({ends[0]: 0, 100: 0, len(data) - 1: len(originals), len(data) - 40:
                 len(originals)})
    for cut, whole in sorted(cuts.items()):
        p = tmp_path / f"cut-{cut}.mcap"
        p.write_bytes(data[:cut])
        shard = ud.Shard(p)
        assert not shard.is_indexed
        got, err = read_until_error(shard, ud.TruncatedShardError)
        assert str(p) in str(err) and err.path == str(p), err
        assert "truncated" in str(err)
        assert err.complete_objects == len(got) == whole, (cut, err)
        assert err.file_bytes == cut and err.valid_bytes <= cut
        assert all(same(a, b) for a, b in zip(got, originals))
        if whole < len(originals):
            lost = originals[whole].object_id
            with pytest.raises(ud.TruncatedShardError, match=str(p)):
                shard.get(lost)
        if whole:
            assert same(shard.get(originals[0].object_id), originals[0])
        with pytest.raises(ud.TruncatedShardError):
            list(shard.annotations())


def test_bad_bytes_in_one_object_spare_the_others(label_shard, tmp_path):
    data = bytearray(label_shard.read_bytes())
    originals = list(ud.Shard(label_shard))
    idx = ud.Shard(label_shard)._index.chunks
    bad = idx[4]  # object 1's clouds and views
    mid = bad.chunk_start_offset + bad.chunk_length // 2
    data[mid] ^= 0xFF
    p = tmp_path / "flipped.mcap"
    p.write_bytes(bytes(data))
    shard = ud.Shard(p)
    assert shard.is_indexed
    got, err = read_until_error(shard, ud.CorruptShardError)
    assert str(p) in str(err) and err.offset == bad.chunk_start_offset
    assert [o.object_id for o in got] == [o.object_id for i, o in enumerate(originals) if i != 1]
    assert all(same(a, b) for a, b in zip(got, [o for i, o in enumerate(originals) if i != 1]))
    # Random access reads only the object's own chunks, so its neighbours are unaffected.
    assert same(shard.get(originals[2].object_id), originals[2])
    with pytest.raises(ud.CorruptShardError, match=str(p)):
        shard.get(originals[1].object_id)
    # Annotations live in chunks of their own and are all intact.
    assert len(list(shard.annotations())) == len(originals)


def test_damaged_summary_falls_back_to_a_scan(label_shard, tmp_path):
    data = bytearray(label_shard.read_bytes())
    data[-60] ^= 0xFF  # inside the summary section, before the footer
    p = tmp_path / "summary.mcap"
    p.write_bytes(bytes(data))
    shard = ud.Shard(p)
    assert not shard.is_indexed
    got, err = read_until_error(shard, ud.CorruptShardError)
    assert "summary" in str(err) and str(p) in str(err)
    assert [o.object_id for o in got] == [o.object_id for o in ud.Shard(label_shard)]


@pytest.mark.parametrize("content", [b"", b"\x89MCA", b"not an mcap file at all" * 10])
def test_not_a_shard(tmp_path, content):
    p = tmp_path / "x.mcap"
    p.write_bytes(content)
    with pytest.raises(ud.NotAShardError, match=str(p)):
        ud.Shard(p)


def test_missing_file(tmp_path):
    with pytest.raises(ud.ShardError, match="missing.mcap"):
        ud.Shard(tmp_path / "missing.mcap")
