"""The episode log in its two forms: episodes.csv while a run trains, episodes.csv.gz once it
has finished (uavpath.experiments.episodes). No training here: the logs are written by hand."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from uavpath.experiments import episodes, rundir
from uavpath.experiments.episodes import COMPRESSED_FILE, EPISODES_FILE

LOG = (b"episode,env_step,return,length,outcome\n"
       + b"".join(b"%d,%d,%.6f,%d,%s\n" % (i, 30 * (i + 1), -1.5 * i + 0.25, 30,
                                          episodes.OUTCOMES[i % 4].encode()) for i in range(500)))


def folder(tmp_path, name="run", log=LOG):
    run = tmp_path / name
    run.mkdir()
    (run / EPISODES_FILE).write_bytes(log)
    return run


def snapshot(run):
    return {p.name: p.read_bytes() for p in run.iterdir()}


def reference_gzip(data: bytes) -> bytes:
    """RFC 1952 by hand: the 10-byte header (deflate, no flags, mtime 0, no extra flags, OS
    unknown), raw deflate at level 6, then CRC-32 and size, little-endian."""
    deflate = zlib.compressobj(6, zlib.DEFLATED, -15)
    body = deflate.compress(data) + deflate.flush()
    header = b"\x1f\x8b\x08\x00" + b"\x00" * 4 + b"\x00\xff"
    return header + body + struct.pack("<II", zlib.crc32(data), len(data))


def test_a_compressed_log_reads_as_the_plain_one(tmp_path):
    run = folder(tmp_path)
    plain = episodes.read_episodes(run)
    assert len(plain["episode"]) == 500 and plain["return"][2] == -2.75 and plain["outcome"][3] == "timeout"
    assert episodes.compress_log(run) == run / COMPRESSED_FILE
    assert sorted(p.name for p in run.iterdir()) == [COMPRESSED_FILE]  # the plain file is gone, no temporary
    assert episodes.log_file(run) == run / COMPRESSED_FILE
    assert episodes.read_log(run) == LOG
    packed = episodes.read_episodes(run)
    assert plain.keys() == packed.keys()
    for key in plain:
        np.testing.assert_array_equal(plain[key], packed[key])
    assert episodes.compress_log(run) is None  # nothing left to compress


def test_the_compressed_log_is_the_same_bytes_for_the_same_rows(tmp_path):
    a, b = folder(tmp_path, "a"), folder(tmp_path, "a-much-longer-folder-name")
    episodes.compress_log(a)
    episodes.compress_log(b)
    data = (a / COMPRESSED_FILE).read_bytes()
    assert data == (b / COMPRESSED_FILE).read_bytes() == reference_gzip(LOG)
    assert data[3] == 0 and data[4:8] == b"\0\0\0\0"  # no file name, modification time 0
    assert len(data) < len(LOG) / 3


def test_a_resume_gets_the_plain_log_back_byte_for_byte(tmp_path):
    run = folder(tmp_path)
    episodes.compress_log(run)
    episodes.decompress_log(run)
    assert snapshot(run) == {EPISODES_FILE: LOG}
    episodes.decompress_log(run)  # nothing to do: a plain log is left alone
    assert snapshot(run) == {EPISODES_FILE: LOG}


def test_with_both_forms_the_plain_log_is_the_log(tmp_path):
    # A crash between writing one form and removing the other leaves both, the plain one is read.
    run = folder(tmp_path)
    episodes.compress_log(run)
    longer = LOG + b"500,15030,1.0,30,success\n"
    (run / EPISODES_FILE).write_bytes(longer)
    assert episodes.log_file(run) == run / EPISODES_FILE and episodes.read_log(run) == longer
    episodes.decompress_log(run)  # the .gz is the leftover
    assert snapshot(run) == {EPISODES_FILE: longer}
    episodes.compress_log(run)
    (run / EPISODES_FILE).write_bytes(longer)
    episodes.compress_log(run)  # the .gz is replaced by the plain log's rows
    assert episodes.read_log(run) == longer and not (run / EPISODES_FILE).exists()


def test_without_a_log_the_plain_name_is_missing(tmp_path):
    with pytest.raises(FileNotFoundError) as info:
        episodes.read_episodes(tmp_path)
    assert info.value.filename == str(tmp_path / EPISODES_FILE)


@pytest.mark.parametrize(
    "damage",
    [lambda data: data[: len(data) // 2],  # cut
     lambda data: data[:40] + bytes([data[40] ^ 0xFF]) + data[41:],  # a flipped byte in the stream
     lambda data: data[:-8] + bytes(8),  # wrong CRC and size
     lambda data: b"episode,env_step\n" + data[:20]],  # not gzip at all
    ids=["cut", "flipped", "crc", "not-gzip"],
)
def test_a_damaged_compressed_log_is_refused_in_one_line(tmp_path, damage):
    run = folder(tmp_path)
    episodes.compress_log(run)
    path = run / COMPRESSED_FILE
    path.write_bytes(damage(path.read_bytes()))
    before = snapshot(run)
    for read in (episodes.read_episodes, episodes.read_log, episodes.decompress_log):
        with pytest.raises(episodes.DamagedLog) as info:
            read(run)
        message = str(info.value)
        assert message.startswith(f"{path}: not a complete gzip file") and "\n" not in message
    assert isinstance(info.value, ValueError)  # as a damaged plain log is, for the report
    assert snapshot(run) == before  # the failed decompress wrote nothing


def test_both_names_of_the_log_are_owned_by_the_run(tmp_path):
    run = folder(tmp_path)
    (run / rundir.MANIFEST).write_text("{}\n")
    for name in (EPISODES_FILE, COMPRESSED_FILE):
        with pytest.raises(rundir.RunDirError, match=f"{name} of the run folder"):
            rundir.check_not_owned(run / name, "--json")
    rundir.check_not_owned(run / "episodes.csv.bz2", "--json")  # another name is the user's
