"""Batch jobs files, input hashes, the summary file and the dispatch queue (no GL)."""

import json
import os

import pytest

from talkinghead.batch.engine import MAX_ATTEMPTS, Dispatcher, Task
from talkinghead.batch.jobs import FileDigests, JobsFormatError, input_hash, read_jobs
from talkinghead.batch.summary import JobRecord, SummaryLog, is_current, read_summary


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "spk.cpkg").write_bytes(b"package bytes")
    (tmp_path / "a.csv").write_text("time,jaw_open\n0,0\n0.4,1\n")
    (tmp_path / "b.txt").write_text("0.0 0.2 a\n")
    (tmp_path / "a.wav").write_bytes(b"audio")
    return tmp_path


def jsonl(folder, *records, name="jobs.jsonl"):
    path = folder / name
    path.write_text("".join((r if isinstance(r, str) else json.dumps(r)) + "\n" for r in records))
    return path


def test_json_lines_resolve_paths_against_the_jobs_file_and_take_defaults(folder, monkeypatch):
    monkeypatch.chdir("/")
    path = jsonl(folder, {"package": "spk.cpkg", "track": "a.csv", "audio": "a.wav", "output": "spk/a.mp4"},
                 "# a comment", "",
                 {"package": "spk.cpkg", "phonemes": "b.txt", "output": "b/%05d.png", "size": [320, 240], "fps": 30,
                  "camera": "profile", "samples": 0})
    jobs = read_jobs(path)
    assert jobs.rejected == ()
    first, second = jobs.jobs
    assert (first.line, first.output, first.driver) == (1, "spk/a.mp4", "track")
    assert first.package == folder / "spk.cpkg" and first.source == folder / "a.csv" and first.audio == folder / "a.wav"
    assert (first.size, first.fps, first.camera, first.samples) == ((512, 512), 25.0, "front", 4)
    assert first.is_video and not second.is_video
    assert (second.line, second.driver, second.size, second.fps, second.camera, second.samples) == (
        4, "phonemes", (320, 240), 30.0, "profile", 0)
    assert [p.name for p in second.output_files(folder, 3)] == ["00000.png", "00001.png", "00002.png"]


def test_a_text_job_holds_its_words_voice_and_rate_and_they_are_hashed(folder):
    record = {"package": "spk.cpkg", "text": "Bob's mother fed me.", "output": "bob.mp4", "voice": "en-gb", "rate": 150}
    (job,) = read_jobs(jsonl(folder, record)).jobs
    assert (job.driver, job.source, job.voice, job.rate, job.audio) == ("text", "Bob's mother fed me.", "en-gb", 150, None)

    def job_hash(**fields):
        return input_hash(read_jobs(jsonl(folder, {**record, **fields})).jobs[0], FileDigests(), version="1")

    base = job_hash()
    assert job_hash() == base
    assert len({base, job_hash(text="Bob's father fed me."), job_hash(voice="en-us"), job_hash(rate=151)}) == 4


def test_csv_with_the_same_columns_gives_the_same_jobs(folder):
    records = [
        {"package": "spk.cpkg", "track": "a.csv", "output": "a.mp4", "size": "256x128", "fps": 50},
        {"package": "spk.cpkg", "phonemes": "b.txt", "audio": "a.wav", "output": "b.mp4", "samples": 2},
    ]
    from_json = read_jobs(jsonl(folder, *records)).jobs
    csv_path = folder / "jobs.csv"
    csv_path.write_text(
        "package,track,phonemes,audio,output,size,fps,samples\n"
        "spk.cpkg,a.csv,,,a.mp4,256x128,50,\n"
        "spk.cpkg,,b.txt,a.wav,b.mp4,,,2\n"
    )
    from_csv = read_jobs(csv_path).jobs
    strip = [(j.output, j.package, j.driver, j.source, j.audio, j.size, j.fps, j.camera, j.samples) for j in from_json]
    assert strip == [(j.output, j.package, j.driver, j.source, j.audio, j.size, j.fps, j.camera, j.samples)
                     for j in from_csv]
    assert [j.line for j in from_csv] == [2, 3]


@pytest.mark.parametrize("record, message", [
    ({"package": "spk.cpkg", "trak": "a.csv", "output": "x.mp4"}, "unknown field 'trak'"),
    ({"package": "spk.cpkg", "output": "x.mp4"}, "expected exactly one of track, fap, phonemes, text, found none"),
    ({"package": "spk.cpkg", "track": "a.csv", "fap": "a.fap", "output": "x.mp4"}, "found track, fap"),
    ({"package": "spk.cpkg", "track": "b.txt", "output": "x.mp4"}, "track: expected a .csv or .json file, found 'b.txt'"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "/abs/x.mp4"}, "output: expected a path inside"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "../x.mp4"}, "output: expected a path inside"),
    ({"package": "spk.cpkg", "track": "a.csv"}, "output: expected a path relative to the output folder, found None"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.png"}, "output: expected a video (.mp4) or an image pattern"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x_%s.png"}, "with one frame field such as frames/%05d.png"),
    ({"track": "a.csv", "output": "x.mp4"}, "package: expected a file path, found None"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "size": "big"}, "size: expected WIDTHxHEIGHT"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "size": "8x8"}, "between 16 and 8192"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "fps": 0}, "fps: expected a positive frame rate"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "fps": True}, "fps: expected a number"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "samples": 3}, "samples: expected one of 0, 2, 4, 8"),
    ({"package": "spk.cpkg", "track": "a.csv", "output": "x.mp4", "camera": "top"}, "camera: expected one of front"),
    ({"package": "spk.cpkg", "text": "  ", "output": "x.mp4"}, "text: expected the words to say, found '  '"),
    ({"package": "spk.cpkg", "text": "hi", "audio": "a.wav", "output": "x.mp4"}, "audio: a text job's audio is its"),
    ({"package": "spk.cpkg", "text": "hi", "rate": 1000, "output": "x.mp4"}, "rate: expected whole words per minute"),
    ({"package": "spk.cpkg", "text": "hi", "voice": 7, "output": "x.mp4"}, "voice: expected an eSpeak NG voice"),
    ({"package": "spk.cpkg", "track": "a.csv", "voice": "en-gb", "output": "x.mp4"}, "voice: only text jobs are spoken"),
])
def test_a_bad_job_is_rejected_with_file_line_and_field(folder, record, message):
    good = {"package": "spk.cpkg", "track": "a.csv", "output": "good.mp4"}
    path = jsonl(folder, good, record)
    jobs = read_jobs(path)
    assert [j.output for j in jobs.jobs] == ["good.mp4"]
    (rejected,) = jobs.rejected
    assert rejected.line == 2 and rejected.error.startswith(f"{path}: line 2: ")
    assert message in rejected.error
    assert rejected.output == ("x.mp4" if record.get("output") == "x.mp4" else "line 2")  # a usable name, or the line


def test_invalid_json_and_duplicate_outputs_are_rejected_under_their_line(folder):
    job = {"package": "spk.cpkg", "track": "a.csv", "output": "a.mp4"}
    jobs = read_jobs(jsonl(folder, job, "{not json", job, "[1, 2]"))
    assert [j.line for j in jobs.jobs] == [1]
    assert [(r.line, r.output) for r in jobs.rejected] == [(2, "line 2"), (3, "line 3"), (4, "line 4")]
    assert "invalid JSON" in jobs.rejected[0].error
    assert "output: 'a.mp4' is also the output of the job on line 1" in jobs.rejected[1].error
    assert "expected a JSON object, found list" in jobs.rejected[2].error


def test_whole_file_problems_raise(folder):
    with pytest.raises(JobsFormatError, match="expected at least one job"):
        read_jobs(jsonl(folder, "# only a comment"))
    bad = folder / "jobs.csv"
    bad.write_text("package,trak,output\nspk.cpkg,a.csv,a.mp4\n")
    with pytest.raises(JobsFormatError, match=r"jobs.csv: line 1: header: expected columns among .* found 'trak'"):
        read_jobs(bad)
    with pytest.raises(FileNotFoundError):
        read_jobs(folder / "absent.jsonl")


def test_input_hash_follows_contents_and_settings_not_names_or_times(folder):
    def job_hash(**fields):
        record = {"package": "spk.cpkg", "track": "a.csv", "output": "a.mp4", **fields}
        return input_hash(read_jobs(jsonl(folder, record)).jobs[0], FileDigests(), version="1")

    base = job_hash()
    assert job_hash() == base
    os.utime(folder / "a.csv", (1, 1))
    (folder / "copy.cpkg").write_bytes((folder / "spk.cpkg").read_bytes())
    assert job_hash() == base and job_hash(package="copy.cpkg") == base
    assert job_hash(size="256x256") != base
    assert job_hash(audio="a.wav") != base
    (folder / "a.csv").write_text("time,jaw_open\n0,0\n0.4,2\n")
    assert job_hash() != base
    with pytest.raises(FileNotFoundError, match="no such package file"):
        job_hash(package="absent.cpkg")


def record(job, status="ok", **fields):
    return JobRecord(job=job, line=1, status=status, frames=fields.pop("frames", 3), hash="h", attempts=1, **fields)


def test_summary_keeps_the_last_record_and_survives_a_torn_line(tmp_path):
    path = tmp_path / "batch-summary.jsonl"
    path.write_text(record("a.mp4", "failed").to_json() + "\n" + record("a.mp4").to_json() + "\n"
                    + record("old.mp4").to_json() + "\n" + '{"job": "b.mp4", "sta')
    previous = read_summary(path)
    assert set(previous) == {"a.mp4", "old.mp4"} and previous["a.mp4"].status == "ok"
    log = SummaryLog(path, previous, ["b.mp4", "a.mp4"])
    log.add(record("a.mp4", "skipped"))
    log.add(record("b.mp4", "failed", error="boom"))
    # Appended as they finish, each on a line of its own after the torn one.
    appended = read_summary(path)
    assert appended["a.mp4"].status == "skipped" and appended["b.mp4"].error == "boom"
    log.close()
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert [(r["job"], r["status"]) for r in lines] == [("b.mp4", "failed"), ("a.mp4", "skipped"), ("old.mp4", "ok")]


def test_only_a_finished_job_with_the_same_hash_and_its_files_is_current(tmp_path):
    out = tmp_path / "a.mp4"
    out.write_bytes(b"video")
    assert is_current(record("a.mp4"), "h", [out])
    assert not is_current(record("a.mp4"), "other", [out])
    assert not is_current(record("a.mp4", "failed"), "h", [out])
    assert not is_current(record("a.mp4"), "h", [out, tmp_path / "missing.png"])
    assert not is_current(None, "h", [out])


class _Job:
    def __init__(self, line, size=(64, 64)):
        self.line, self.size, self.camera, self.samples = line, size, "front", 4
        self.view, self.zoom, self.orbit = "full", 1.0, (0.0, 0.0)


def test_dispatcher_prefers_the_workers_renderer_and_retries_once_first():
    tasks = [Task(job=_Job(1), digest="A", hash="1"), Task(job=_Job(2), digest="B", hash="2"),
             Task(job=_Job(3), digest="A", hash="3")]
    dispatcher = Dispatcher(tasks)
    first = dispatcher.next_for(None)
    assert first.job.line == 1
    assert dispatcher.next_for(first.renderer_key).job.line == 3  # same package and view: same renderer
    retry = dispatcher.lost(first)
    assert retry.attempt == 2 and dispatcher.running == 1
    assert dispatcher.next_for(None) is retry  # a retry goes first
    assert MAX_ATTEMPTS == 2 and dispatcher.lost(retry) is None
    assert dispatcher.next_for(None).job.line == 2
    dispatcher.done(tasks[1])
    dispatcher.done(tasks[2])
    assert dispatcher.finished


def test_ray_address_is_checked_so_a_jobs_file_after_a_bare_ray_is_not_taken_for_one(capsys):
    from talkinghead.cli import main

    with pytest.raises(SystemExit) as info:
        main(["batch", "--ray", "jobs.jsonl", "-o", "out"])
    assert info.value.code == 2
    assert "expected local, auto, HOST:PORT or ray://HOST:PORT, found 'jobs.jsonl'" in capsys.readouterr().err
