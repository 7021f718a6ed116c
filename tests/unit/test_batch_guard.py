"""What a batch must not destroy: OUTDIR's lock, outputs over inputs, colliding patterns, a full
disk under the summary, an unreachable cluster (no GL)."""

import errno
import json
import os
import socket

import pytest

from runtime.errors import OutputError
from talkinghead.batch.guard import BatchLockedError, OutdirLock, refuse_outputs_over_inputs
from talkinghead.batch.jobs import read_jobs
from talkinghead.batch.summary import JobRecord, SummaryLog, read_summary


@pytest.fixture
def folder(tmp_path):
    (tmp_path / "spk.cpkg").write_bytes(b"package bytes")
    (tmp_path / "a.csv").write_text("time,jaw_open\n0,0\n0.4,1\n")
    (tmp_path / "a.wav").write_bytes(b"audio")
    (tmp_path / "frames").mkdir()
    (tmp_path / "frames" / "7.png").write_bytes(b"an input image")
    return tmp_path


def jsonl(folder, *records, name="jobs.jsonl", bom=False):
    path = folder / name
    text = "".join(json.dumps({"package": "spk.cpkg", "track": "a.csv", **r}) + "\n" for r in records)
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode())
    return path


def test_a_jobs_file_with_a_byte_order_mark_is_read(folder):
    jobs = read_jobs(jsonl(folder, {"output": "a.mp4"}, bom=True))
    assert [j.output for j in jobs.jobs] == ["a.mp4"] and not jobs.rejected
    csv = folder / "jobs.csv"
    csv.write_bytes(b"\xef\xbb\xbfpackage,track,output\nspk.cpkg,a.csv,b.mp4\n")
    assert [j.output for j in read_jobs(csv).jobs] == ["b.mp4"]


@pytest.mark.parametrize("first, second", [
    ("seq/%d.png", "seq/%01d.png"),
    ("seq/%d.png", "seq/%05d.png"),  # frame 12345 is 12345.png in both
    ("seq/f%d.png", "seq/f1%d.png"),  # frame 10 of the one is frame 0 of the other
])
def test_image_patterns_that_can_name_the_same_files_are_refused(folder, first, second):
    path = jsonl(folder, {"output": first}, {"output": second}, {"output": "seq/g%d.png"})
    jobs = read_jobs(path)
    assert [j.output for j in jobs.jobs] == [first, "seq/g%d.png"]
    (rejected,) = jobs.rejected
    assert rejected.error == (f"{path}: line 2: output: {second!r} can name the same files as {first!r}, the output "
                              f"of the job on line 1; give the frames another name or folder")


def test_an_output_in_the_staging_folder_is_refused(folder):
    jobs = read_jobs(jsonl(folder, {"output": ".batch-staging/a.mp4"}))
    assert not jobs.jobs and ".batch-staging/ is the batch's own staging folder" in jobs.rejected[0].error


def test_an_output_that_would_replace_an_input_is_refused(folder):
    path = jsonl(
        folder,
        {"audio": "a.wav", "output": "a.mp4"},
        {"output": "mine.mp4", "audio": "mine.mp4"},  # its own audio
        {"output": "frames/%d.png"},  # frames/7.png is the next job's audio
        {"audio": "frames/7.png", "output": "x.mp4"},
        {"output": "jobs.jsonl.mp4"},
    )
    (folder / "mine.mp4").write_bytes(b"audio in a video")
    checked = refuse_outputs_over_inputs(read_jobs(path), folder)
    assert [j.output for j in checked.jobs] == ["a.mp4", "x.mp4", "jobs.jsonl.mp4"]
    assert sorted(errors := {r.line: r.error for r in checked.rejected}) == [2, 3]
    assert errors[2] == (f"{path}: line 2: output: 'mine.mp4' would replace {folder / 'mine.mp4'}, the audio of "
                         f"this job; choose another output")
    assert f"would replace {folder / 'frames/7.png'}, the audio of the job on line 4" in errors[3]
    # Elsewhere nothing collides.
    assert len(refuse_outputs_over_inputs(read_jobs(path), folder / "out").jobs) == 5


def test_a_second_batch_on_one_outdir_is_refused_naming_the_folder_and_the_holder(tmp_path):
    with OutdirLock(tmp_path):
        assert (tmp_path / ".batch-lock").read_text() == f"{os.getpid()}\n"
        with pytest.raises(BatchLockedError) as info:
            with OutdirLock(tmp_path):
                pass
        assert str(info.value) == (f"{tmp_path}: another batch (pid {os.getpid()}) is writing into this output "
                                   f"folder; wait for it to end or choose another -o")
    assert not (tmp_path / ".batch-lock").exists()
    with OutdirLock(tmp_path):  # free again once the first has ended
        pass


def test_the_cli_refuses_the_second_batch_in_one_line(tmp_path, capsys):
    from talkinghead.cli import main

    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(json.dumps({"package": "p.cpkg", "track": "a.csv", "output": "a.mp4"}) + "\n")
    out = tmp_path / "out"
    out.mkdir()
    with OutdirLock(out):
        assert main(["batch", str(jobs), "-o", str(out), "-q"]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"talkinghead batch: error: {out}: another batch (pid {os.getpid()}) is "
                                        f"writing into this output folder; wait for it to end or choose another -o"]
    assert sorted(p.name for p in out.iterdir()) == []  # the summary of the running batch untouched


def test_a_summary_line_that_cannot_be_written_whole_is_cut_off_and_names_the_file(tmp_path, monkeypatch):
    path = tmp_path / "batch-summary.jsonl"
    log = SummaryLog(path, {}, ["a.mp4", "b.mp4"])
    log.add(JobRecord(job="a.mp4", line=1, status="ok", frames=3, hash="sha256:1"))
    real_write = os.write

    def full_disk(fd, data):
        real_write(fd, data[:10])  # the disk takes part of the line, then is full
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "write", full_disk)
    with pytest.raises(OutputError) as info:
        with log:
            log.add(JobRecord(job="b.mp4", line=2, status="ok", frames=3, hash="sha256:2"))
    monkeypatch.undo()
    assert str(info.value) == f"{path}: No space left on device"
    assert path.read_text().count("\n") == 1 and path.read_text().endswith("\n")  # no torn record
    assert list(read_summary(path)) == ["a.mp4"]


def test_the_pool_takes_a_driver_error_for_what_it_is_not_for_a_dead_worker():
    from talkinghead.batch.engine import Dispatcher, Outcome, Task
    from talkinghead.batch.pool import LocalPool

    class Conn:
        messages = [("done", Outcome(ok=True, frames=1))]

        def poll(self):
            return bool(self.messages)

        def recv(self):
            return self.messages.pop(0)

    class Process:
        pid = 1

        @staticmethod
        def is_alive():
            return True

    class Worker:
        conn, process, task, stage = Conn(), Process(), Task(job=None, digest="d", hash="h"), None

        def release_stage(self):
            self.task = None

    def finished(task, outcome):
        raise OutputError(errno.ENOSPC, "No space left on device", "out/batch-summary.jsonl")

    dispatcher = Dispatcher([])
    dispatcher.running = 1
    with pytest.raises(OutputError, match="batch-summary.jsonl: No space left"):
        LocalPool._service(Worker(), dispatcher, lambda *a: None, finished)


def test_ray_at_an_address_where_nothing_listens_fails_at_once():
    from talkinghead.batch.ray_engine import ClusterError, _check_reachable

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    for address in (f"127.0.0.1:{port}", f"ray://127.0.0.1:{port}"):
        with pytest.raises(ClusterError, match=rf"--ray {address}: cannot connect to a Ray cluster \(Connection "
                                               rf"refused at 127.0.0.1:{port}\)"):
            _check_reachable(address)


def test_a_jobs_errors_at_render_time_name_its_line_and_give_batchs_advice(folder):
    from runtime.limits import FrameLimitError
    from speech.errors import TextError, VoiceError
    from talkinghead.batch.worker import job_error

    path = folder / "jobs.jsonl"
    path.write_text("".join(json.dumps({"package": "spk.cpkg", **r}) + "\n" for r in (
        {"track": "a.csv", "output": "a.mp4", "fps": 1e9}, {"text": "hi", "voice": "xx", "output": "b.mp4"},
        {"text": "?!", "output": "c.mp4"})))
    fast, voiced, spoken = read_jobs(path).jobs
    limit = FrameLimitError("duration 0.4 s at 1e+09 fps is 400,000,001 frames, over the limit of 1,000,000 "
                            "(--max-frames raises it)")
    assert job_error(fast, limit) == (f"{path}: line 1: fps 1e+09: duration 0.4 s at 1e+09 fps is 400,000,001 "
                                      f"frames, over the limit of 1,000,000 (a batch job's limit: lower its fps or "
                                      f"split the job)")
    assert job_error(voiced, VoiceError("--voice 'xx': eSpeak NG has no such voice")) == (
        f"{path}: line 2: voice 'xx': eSpeak NG has no such voice")
    assert job_error(spoken, TextError("text '?!': no speakable words")) == (
        f"{path}: line 3: text: text '?!': no speakable words")


def test_an_output_folder_that_is_a_file_is_refused_in_words(folder):
    from talkinghead.batch.run import BatchOutputError, run_batch

    afile = folder / "notes.txt"
    afile.write_text("mine")
    with pytest.raises(BatchOutputError, match=rf"^-o {afile}: expected an output folder, found a file$"):
        run_batch(jsonl(folder, {"output": "a.mp4"}), afile)
    assert afile.read_text() == "mine"
