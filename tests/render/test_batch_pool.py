"""`talkinghead batch` on the local pool: failures recorded, reruns skip, dead workers lose nothing."""

import json
import os
import signal

import av
import pytest

from talkinghead.batch import LocalPool, read_summary, run_batch
from talkinghead.cli import main

from .conftest import LONG_FRAMES, SHORT_FRAMES

pytestmark = [pytest.mark.render, pytest.mark.gl]

SMALL = {"size": "64x64"}


def summary(out):
    return read_summary(out / "batch-summary.jsonl")


def decoded_frames(path):
    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


def files_under(folder):
    return sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file())


def test_bad_jobs_are_recorded_the_others_render_and_reruns_skip_what_is_done(batch_inputs, tmp_path, capsys,
                                                                              no_processes_left):
    jobs = batch_inputs.jobs(
        {"track": "short.csv", "output": "spk/short.mp4", **SMALL},
        {"track": "bad.csv", "output": "bad.mp4", **SMALL},
        {"track": "short.csv", "output": "frames/short_%03d.png", "size": "64x48", "camera": "three_quarter"},
        {"track": "short.csv", "output": "typo.mp4", "samples": 3},
        {"track": "short.csv", "output": "missing.mp4", "package": str(tmp_path / "absent.cpkg")},
    )
    out = tmp_path / "out"
    assert main(["batch", str(jobs), "-o", str(out), "--workers", "2"]) == 1
    captured = capsys.readouterr()
    assert "2 rendered, 3 failed, 0 skipped" in captured.out
    assert f"failed: bad.mp4: {batch_inputs.folder / 'bad.csv'}, line 2, column 'jaw_open'" in captured.err
    records = summary(out)
    assert {job: r.status for job, r in records.items()} == {
        "spk/short.mp4": "ok", "bad.mp4": "failed", "frames/short_%03d.png": "ok", "typo.mp4": "failed",
        "missing.mp4": "failed",
    }
    assert "samples: expected one of 0, 2, 4, 8, found 3" in records["typo.mp4"].error
    assert records["missing.mp4"].error == f"{tmp_path / 'absent.cpkg'}: no such package file"
    assert records["spk/short.mp4"].frames == SHORT_FRAMES == decoded_frames(out / "spk/short.mp4")
    assert records["spk/short.mp4"].attempts == 1 and records["spk/short.mp4"].hash.startswith("sha256:")
    assert files_under(out) == sorted(
        ["batch-summary.jsonl", "spk/short.mp4"] + [f"frames/short_{i:03d}.png" for i in range(SHORT_FRAMES)]
    )
    video_time = (out / "spk/short.mp4").stat().st_mtime_ns

    assert main(["batch", str(jobs), "-o", str(out), "-q"]) == 1
    assert capsys.readouterr().out == ""
    rerun = summary(out)
    assert [rerun[j].status for j in ("spk/short.mp4", "frames/short_%03d.png", "bad.mp4")] == ["skipped", "skipped", "failed"]
    assert rerun["spk/short.mp4"].frames == SHORT_FRAMES
    assert (out / "spk/short.mp4").stat().st_mtime_ns == video_time

    # Mend the bad track and lose one frame of the sequence: only those two jobs render again.
    (batch_inputs.folder / "bad.csv").write_text("time,jaw_open\n0,0\n0.2,1\n")
    (out / "frames/short_007.png").unlink()
    assert main(["batch", str(jobs), "-o", str(out)]) == 1
    assert "2 rendered, 2 failed, 1 skipped" in capsys.readouterr().out
    final = summary(out)
    assert final["bad.mp4"].status == "ok" and final["frames/short_%03d.png"].status == "ok"
    assert (out / "frames/short_007.png").is_file()
    lines = [json.loads(line) for line in (out / "batch-summary.jsonl").read_text().splitlines()]
    assert [r["line"] for r in lines] == [1, 2, 3, 4, 5]  # one record per job, in jobs-file order


def test_batch_frames_are_plays_frames_byte_for_byte(batch_inputs, batch_package, tmp_path, no_processes_left):
    from runtime.package import load_package
    from runtime.tracks import read_track
    from talkinghead.playback import View, play

    view = {"track": "short.csv", "size": "80x64", "camera": "profile", "samples": 2}
    jobs = batch_inputs.jobs({**view, "output": "f/%03d.png"}, {**view, "output": "g/%03d.png"})
    events = []
    # Two workers share the cores (each rasterises on fewer threads than play does here).
    report = run_batch(jobs, tmp_path / "out", engine=LocalPool(2), quiet=True, on_progress=events.append)
    assert report.failed == 0
    for job in ("f/%03d.png", "g/%03d.png"):
        mine = [e for e in events if e.job == job]
        assert mine[0].done == 1 and mine[-1].done == mine[-1].total == SHORT_FRAMES
    package = load_package(batch_package)
    play(package, read_track(batch_inputs.folder / "short.csv", parameters=package.parameter_names),
         tmp_path / "play/%03d.png", view=View(size=(80, 64), camera="profile", samples=2), quiet=True)
    names = files_under(tmp_path / "play")
    assert len(names) == SHORT_FRAMES
    for folder in ("f", "g"):
        assert files_under(tmp_path / "out" / folder) == names
        for name in names:
            assert (tmp_path / "out" / folder / name).read_bytes() == (tmp_path / "play" / name).read_bytes(), name


def kill_worker_of(job, *, times):
    """An on_progress hook that SIGKILLs the worker rendering ``job`` mid-job, on ``times`` attempts."""
    killed = []

    def hook(event):
        if event.job == job and event.done < event.total and event.worker not in killed and len(killed) < times:
            os.kill(event.worker, signal.SIGKILL)
            killed.append(event.worker)

    hook.killed = killed
    return hook


def test_killing_a_worker_mid_job_loses_nothing(batch_inputs, tmp_path, no_processes_left):
    jobs = batch_inputs.jobs(
        {"track": "short.csv", "output": "a.mp4", **SMALL},
        {"track": "long.csv", "output": "long/%03d.png", **SMALL},
        {"track": "short.csv", "output": "b/%03d.png", **SMALL},
    )
    reference = run_batch(jobs, tmp_path / "reference", engine=LocalPool(2), quiet=True)
    assert reference.failed == 0
    hook = kill_worker_of("long/%03d.png", times=1)
    report = run_batch(jobs, tmp_path / "out", engine=LocalPool(2), quiet=True, on_progress=hook)
    assert len(hook.killed) == 1
    records = summary(tmp_path / "out")
    assert all(r.status == "ok" for r in records.values()), records
    assert records["long/%03d.png"].attempts == 2 and records["long/%03d.png"].frames == LONG_FRAMES
    assert report.failed == 0 and records["a.mp4"].attempts == 1
    names = files_under(tmp_path / "reference")
    assert files_under(tmp_path / "out") == names  # nothing missing, no staging or temporary files left
    for name in names:
        if name.endswith(".png"):
            assert (tmp_path / "out" / name).read_bytes() == (tmp_path / "reference" / name).read_bytes(), name
    assert decoded_frames(tmp_path / "out/a.mp4") == SHORT_FRAMES


def test_a_text_job_speaks_with_espeak_as_say_does(batch_inputs, tmp_path, no_processes_left):
    jobs = batch_inputs.jobs(
        {"text": "Bob's mother fed me.", "output": "bob.mp4", **SMALL},
        {"text": "Bob's mother fed me.", "output": "bob/%03d.png", **SMALL},
    )
    report = run_batch(jobs, tmp_path / "out", engine=LocalPool(2), quiet=True)
    assert report.failed == 0, [r.error for r in report.records]
    video, images = (summary(tmp_path / "out")[job] for job in ("bob.mp4", "bob/%03d.png"))
    assert video.frames == images.frames > 25  # the speech lasts over a second, the track as long
    with av.open(str(tmp_path / "out/bob.mp4")) as container:
        (audio,) = container.streams.audio
        assert audio.codec_context.name == "aac"
        seconds = float(container.duration) / av.time_base
    assert abs(seconds - video.frames / 25) < 0.1
    assert len(files_under(tmp_path / "out/bob")) == images.frames


def test_a_job_whose_worker_dies_twice_fails_alone(batch_inputs, tmp_path, no_processes_left):
    jobs = batch_inputs.jobs(
        {"track": "long.csv", "output": "long.mp4", **SMALL},
        {"track": "short.csv", "output": "short.mp4", **SMALL},
    )
    hook = kill_worker_of("long.mp4", times=2)
    report = run_batch(jobs, tmp_path / "out", engine=LocalPool(2), quiet=True, on_progress=hook)
    assert len(hook.killed) == 2 and report.failed == 1
    records = summary(tmp_path / "out")
    assert records["long.mp4"].status == "failed" and records["long.mp4"].attempts == 2
    assert records["long.mp4"].error == f"worker process {hook.killed[1]} died (signal SIGKILL), on each of 2 attempts"
    assert records["short.mp4"].status == "ok"
    assert files_under(tmp_path / "out") == ["batch-summary.jsonl", "short.mp4"]


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_stopped_batch_leaves_no_temporary_folder_and_no_warning(batch_package, tmp_path, signum,
                                                                   no_processes_left):
    import subprocess
    import sys
    import time

    # 16 s of track: the workers are still busy when the signal comes.
    (tmp_path / "long.csv").write_text("time,jaw_open\n" + "".join(f"{i * 0.04:.2f},{i % 10 / 5}\n" for i in range(400)))
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text("".join(json.dumps({"package": str(batch_package), "track": "long.csv", "output": output, **SMALL})
                            + "\n" for output in ("a/%03d.png", "b.mp4")))
    scratch = tmp_path / "tmp"
    scratch.mkdir()
    driver = subprocess.Popen(
        [sys.executable, "-m", "talkinghead", "batch", str(jobs), "-o", str(tmp_path / "out"), "--workers", "2", "-q"],
        env={**os.environ, "TMPDIR": str(scratch)}, stderr=subprocess.PIPE, text=True, start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while len(list(scratch.iterdir())) < 2 and time.monotonic() < deadline:  # each busy worker's scratch folder
        time.sleep(0.1)
    assert len(list(scratch.iterdir())) == 2, "the workers never started their jobs"
    # Ctrl-C reaches the whole process group; SIGTERM (a service manager's stop) the driver alone.
    os.killpg(driver.pid, signum) if signum == signal.SIGINT else driver.send_signal(signum)
    _, err = driver.communicate(timeout=60)
    assert driver.returncode == 128 + signum
    assert len(err.strip().splitlines()) == 1 and "leaked" not in err and "Traceback" not in err, err
    assert list(scratch.iterdir()) == []
    assert files_under(tmp_path / "out") == ["batch-summary.jsonl"]
