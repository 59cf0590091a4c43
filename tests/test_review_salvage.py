"""Review of a recording cut short: what is readable up to the cut is reviewed, and the review says so.

One real recording (synthetic traffic through :class:`telemetry.recorder.Recorder`, flushed every
``_FLUSH_EVERY`` payloads), the file's size and the recorder's counters noted after every flush;
copies of it cut at chosen bytes. After flush k the file ends between two messages, so a cut at
or a few bytes past that size leaves exactly what flush k had written readable, which is what the
assertions compare against (with the uncut recording's samples and with what was fed).
"""

from __future__ import annotations

import json
import os
import struct

import numpy as np
import pytest

from link.signing import SigningKey
from telemetry import review
from telemetry.recorder import Recorder
from telemetry.rrdread import RecordingError, read_recording, walk_frames
from telemetry.synthetic import make_traffic

_FLUSH_EVERY = 80
_DURATION_S = 0.6


@pytest.fixture(scope="module")
def rec(tmp_path_factory):
    """The uncut recording: its bytes, final statistics, and (size, stats) after every flush."""
    key = SigningKey.generate()
    tr = make_traffic(_DURATION_S, key=key, seed=4)
    path = tmp_path_factory.mktemp("salvage") / "run.rrd"
    r = Recorder(path, None, key=key)
    r.flush()  # the static scene and the blueprint on disk: flush 0
    flushes = [(path.stat().st_size, r.stats())]
    for i, (k, p, t) in enumerate(tr.payloads):
        r.on_payload(k, p, t)
        if i % _FLUSH_EVERY == _FLUSH_EVERY - 1:
            r.flush()
            flushes.append((path.stat().st_size, r.stats()))
    r.close()
    final = r.stats() | {"stopped_by": "plant poweroff"}  # as `drogue-hil record` writes it at its end
    full = review.Run(read_recording(path, review._WANTED))
    return {"traffic": tr, "path": path, "data": path.read_bytes(), "flushes": flushes, "final": final, "full": full}


def _boundaries(data: bytes) -> list[tuple[int, int, int]]:
    """(offset, kind, total bytes) of every message, read off the framing independently of rrdread."""
    out, off = [], 12
    while off < len(data):
        kind, n = struct.unpack_from("<QQ", data, off)
        out.append((off, kind, 16 + n))
        off += 16 + n
        if kind == 0:
            break
    return out


def _cut(rec, tmp_path, nbytes: int, stats: dict | None = None, summary: dict | None = None):
    """A run folder holding the first ``nbytes`` of the recording and, if given, its recorder.json
    and summary.json."""
    d = tmp_path / f"cut{nbytes}"
    d.mkdir()
    f = d / "run.rrd"
    f.write_bytes(rec["data"][:nbytes])
    if stats is not None:
        (d / "recorder.json").write_text(json.dumps(stats | {"rrd": str(f)}))
    if summary is not None:
        (d / "summary.json").write_text(json.dumps(summary | {"recording": {"rrd": str(f)}}))
    return f


def _plant_prefix_matches(run: review.Run, rec, n: int) -> None:
    full, fed_t, fed_p = rec["full"], *rec["traffic"].fed["/plant/p_TD_T"]
    assert len(run.t_ns) == n
    np.testing.assert_array_equal(run.t_ns, full.t_ns[:n])  # exact: the recovered prefix of the uncut file
    np.testing.assert_array_equal(run.p, full.p[:n])
    np.testing.assert_array_equal(run.t_ns, np.asarray(fed_t[:n], dtype=np.int64))  # and what was fed
    np.testing.assert_array_equal(run.p, np.asarray(fed_p[:n]))


def test_the_uncut_recording_is_complete_and_its_sample_count_is_the_recorders(rec, tmp_path):
    f = _cut(rec, tmp_path, len(rec["data"]), rec["final"])
    run = review.Run(read_recording(f, review._WANTED))
    c = run.coverage
    assert c["closed"] and c["cut"] is None and c["complete"] is True and c["notes"] == []
    assert c["samples"] == rec["final"]["samples_logged"] and c["samples_lost"] == 0
    assert c["plant_records"] == rec["final"]["keys"]["telemetry/plant"]["decoded"] == len(rec["full"].t_ns)


@pytest.mark.parametrize(("k", "past", "inside"), [
    (2, 0, None),               # at a message boundary: whole, just not closed
    (2, 7, "message header"),   # 7 bytes into the next message's 16-byte header
    (3, 16 + 40, "message"),    # 40 bytes into the next message's payload
    (1, None, "message"),       # one byte short of the end of the next message
])
def test_a_cut_recording_gives_back_what_was_written_before_the_cut(rec, tmp_path, k, past, inside):
    size_k, stats_k = rec["flushes"][k]
    nxt = next(b for b in _boundaries(rec["data"]) if b[0] == size_k)
    cut = size_k + (nxt[2] - 1 if past is None else past)
    fr = walk_frames(_cut(rec, tmp_path, cut))
    assert (fr.size, fr.readable, fr.closed, fr.cut) == (cut, size_k, False, inside)
    if inside == "message":
        assert fr.cut_message == (nxt[1], nxt[2], cut - size_k)
    # disk full: the recorder finished and counted everything, the file lost its end
    f = tmp_path / f"cut{cut}" / "run.rrd"
    (f.parent / "recorder.json").write_text(json.dumps(rec["final"] | {"rrd": str(f)}))
    run = review.Run(read_recording(f, review._WANTED))
    n_k = stats_k["keys"]["telemetry/plant"]["decoded"]
    _plant_prefix_matches(run, rec, n_k)
    c = run.coverage
    assert c["samples"] == stats_k["samples_logged"]  # every sample of flush k, none of flush k + 1
    assert c["samples_lost"] == rec["final"]["samples_logged"] - stats_k["samples_logged"] > 0
    assert c["plant_records_lost"] == len(rec["full"].t_ns) - n_k
    assert c["covers_s"] == rec["full"].t_ns[n_k - 1] * 1e-9 and c["complete"] is False
    (note,) = c["notes"]
    assert note.startswith("recording ends early: run.rrd ")
    if inside is None:
        assert f"ends at byte {cut:,} between two messages" in note
    else:
        assert f"is cut inside a {inside} at byte {cut:,}: readable up to byte {size_k:,} of {cut:,}" in note
    assert f"{c['samples_lost']:,} samples lost at the cut" in note
    assert "the file was cut afterwards (a copy cut short) or the disk filled up" in note


def test_a_killed_recorder_is_said_so_and_the_run_summary_gives_the_runs_length(rec, tmp_path, capsys):
    size_k, stats_k = rec["flushes"][3]
    cut = size_k + 100
    nxt = next(b for b in _boundaries(rec["data"]) if b[0] == size_k)
    killed = stats_k | {"stopped_by": None}  # what recorder.json holds between two flushes
    failure = "recording incomplete: the recorder (killed by SIGKILL) wrote no final statistics"
    f = _cut(rec, tmp_path, cut, killed, {"duration_s": _DURATION_S, "failures": [failure]})
    assert review.main([str(f.parent), "--json"]) == 0  # a run folder stands for its run.rrd
    (m,) = json.loads(capsys.readouterr().out)["recordings"]
    c = m["recording"]
    assert c["cut"] == {"inside": "message", "at_byte": cut, "readable_to_byte": size_k,
                        "message_bytes": nxt[2], "message_written": 100,
                        "closing_message": False}
    assert c["run_s"] == _DURATION_S and c["run_s_from"] == "summary.json" and c["stopped_by"] is None
    assert c["samples"] == c["samples_logged"] == stats_k["samples_logged"] and c["samples_lost"] == 0
    assert m["samples"] == stats_k["keys"]["telemetry/plant"]["decoded"]
    note = c["notes"][0]
    assert f"after t = {c['covers_s']:.3f} s of the run's {_DURATION_S:.3f} s (summary.json)" in note
    assert "as of the recorder's last flush) are readable: what it wrote after that flush is lost" in note
    assert "why: the recorder did not finish" in note and "killed" in note
    assert c["notes"][1] == f"the run summary says: {failure}."
    assert "ends early" in (f.parent / "review" / "report.md").read_text()
    # the human text says the same under the file's line
    assert review.main([str(f), "--out", str(tmp_path / "h"), "--quiet"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(str(f)) and out[1] == "  " + note


def test_without_recorder_statistics_the_cut_is_reported_and_why_is_unknown(rec, tmp_path):
    size_k, _ = rec["flushes"][2]
    f = _cut(rec, tmp_path, size_k + 3)
    r = read_recording(f, review._WANTED)
    run = review.Run(r)
    c = run.coverage
    assert c["complete"] is False and c["samples_logged"] is None and c["recorder_stats"] is None
    assert c["run_s"] is None and "(the run's length is unknown)" in c["notes"][0]
    assert "how many samples were lost is unknown; why is unknown." in c["notes"][0]
    assert c["notes"][1].startswith("no recorder.json beside run.rrd: the recorder's statistics are missing")
    run.meta["duration_s"] = 2.5  # what the plant's run_info plans (no summary.json here)
    c = review.recording_coverage(run, r)
    assert (c["run_s"], c["run_s_from"]) == (2.5, "planned, run_info")
    assert f"after t = {c['covers_s']:.3f} s of the run's 2.500 s (planned, run_info)" in c["notes"][0]


def test_a_whole_file_without_statistics_or_stopped_early_is_not_called_complete(rec, tmp_path):
    whole = len(rec["data"])
    c = review.Run(read_recording(_cut(rec, tmp_path, whole), review._WANTED)).coverage
    assert c["complete"] is None and c["notes"][0].startswith("no recorder.json beside run.rrd")
    d = tmp_path / "term"
    d.mkdir()
    f = d / "run.rrd"
    f.write_bytes(rec["data"])
    (d / "recorder.json").write_text(json.dumps(rec["final"] | {"stopped_by": "SIGTERM"}))
    c = review.Run(read_recording(f, review._WANTED)).coverage
    assert c["complete"] is False and c["cut"] is None
    (note,) = c["notes"]
    assert note.startswith("recording incomplete: the recorder was stopped by SIGTERM before the plant's poweroff")
    (d / "recorder.json").write_text("{ half a file")
    c = review.Run(read_recording(f, review._WANTED)).coverage
    assert c["complete"] is None and "recorder.json is unreadable" in c["notes"][0]


def test_a_cut_in_the_closing_manifest_loses_no_data(rec, tmp_path):
    end = next(b for b in _boundaries(rec["data"]) if b[1] == 0)
    f = _cut(rec, tmp_path, end[0] + end[2] // 2, rec["final"])
    run = review.Run(read_recording(f, review._WANTED))
    _plant_prefix_matches(run, rec, len(rec["full"].t_ns))
    c = run.coverage
    assert c["cut"]["closing_message"] and c["samples_lost"] == 0 and c["complete"] is True
    assert c["notes"] == [f"run.rrd's closing message (its manifest) is cut at byte {end[0] + end[2] // 2:,}: "
                          "every data message is whole."]


@pytest.mark.parametrize(("nbytes", "reason"), [
    (0, "the file is empty (0 bytes)"),
    (5, "the file is cut at byte 5, inside its 12-byte file header"),
    (12, "the file holds only its 12-byte file header"),
    (12 + 9, "the file is cut at byte 21, inside its first message"),
])
def test_nothing_readable_fails_naming_the_file_and_the_reason(rec, tmp_path, capsys, nbytes, reason):
    f = _cut(rec, tmp_path, nbytes, rec["final"])
    with pytest.raises(RecordingError, match="nothing readable"):
        read_recording(f)
    assert review.main([str(f), "--json"]) == 2
    captured = capsys.readouterr()
    assert captured.err.strip() == f"drogue-hil review: {f}: nothing readable: {reason}" and captured.out == ""


def test_a_cut_before_the_first_plant_data_fails_saying_where_the_file_ends(rec, tmp_path, capsys):
    size_0, _ = rec["flushes"][0]  # the static scene only: no run_info, no plant rows yet
    f = _cut(rec, tmp_path, size_0 + 20)
    assert review.main([str(f), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert f"{f}: no run_info record" in err and f"the file is cut inside a message at byte {size_0 + 20:,}" in err


def test_the_salvage_leaves_the_cut_file_as_it_was(rec, tmp_path):
    size_k, _ = rec["flushes"][2]
    f = _cut(rec, tmp_path, size_k + 50)
    before = (f.read_bytes(), os.stat(f).st_mtime_ns)
    read_recording(f)
    assert (f.read_bytes(), os.stat(f).st_mtime_ns) == before and sorted(p.name for p in f.parent.iterdir()) == [
        "run.rrd"]
