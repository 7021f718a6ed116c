"""The framing options: --view, --zoom, --orbit on every command that renders (one helper in
talkinghead.options), and the batch jobs' view, zoom and orbit fields (no GL)."""

import json

import pytest

from talkinghead.batch.jobs import FileDigests, input_hash, read_jobs
from talkinghead.cli import create_parser, main

RENDERING = {
    "render": ["example", "-o", "x.png"], "play": ["example", "t.csv", "-o", "x.mp4"],
    "say": ["hello", "-o", "x.mp4"], "lipsync": ["s.wav", "-o", "x.csv"], "stream": ["example", "-o", "x.mp4"],
    "demo": [],
}


@pytest.mark.parametrize("command", sorted(RENDERING))
def test_every_rendering_command_takes_view_zoom_and_orbit(command):
    parser = create_parser()
    args = parser.parse_args([command, *RENDERING[command], "--view", "upper", "--zoom", "1.5", "--orbit", "30,-10"])
    assert (args.view, args.zoom, tuple(args.orbit)) == ("upper", 1.5, (30.0, -10.0))
    defaults = parser.parse_args([command, *RENDERING[command]])
    assert defaults.view == ("head" if command == "demo" else "full")
    assert (defaults.zoom, tuple(defaults.orbit)) == (1.0, (0.0, 0.0))


@pytest.mark.parametrize("argv, message", [
    (["--view", "face"], "invalid choice: 'face'"),
    (["--zoom", "0"], "expected a positive finite number"),
    (["--zoom", "50"], "expected a zoom from 0.1 to 10"),
    (["--orbit", "30"], "expected YAW,PITCH in degrees"),
    (["--orbit", "0,90"], "PITCH within +-80 degrees"),
])
def test_bad_framing_is_a_usage_error_that_says_what_was_expected(argv, message, capsys):
    with pytest.raises(SystemExit) as info:
        main(["render", "example", "-o", "x.png", *argv])
    assert info.value.code == 2 and message in capsys.readouterr().err


def test_the_help_shows_the_framing_defaults_as_one_types_them(capsys):
    with pytest.raises(SystemExit):
        main(["demo", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--view {head,upper,full}" in text and "(default: head)" in text and "(default: 0,0)" in text


def test_batch_jobs_carry_view_zoom_and_orbit_and_the_command_line_gives_the_defaults(tmp_path):
    (tmp_path / "spk.cpkg").write_bytes(b"package bytes")
    (tmp_path / "a.csv").write_text("time,jaw_open\n0,0\n0.4,1\n")
    records = [{"package": "spk.cpkg", "track": "a.csv", "output": "a.mp4"},
               {"package": "spk.cpkg", "track": "a.csv", "output": "b.mp4", "view": "head", "zoom": 2,
                "orbit": [30, 10]},
               {"package": "spk.cpkg", "track": "a.csv", "output": "c.mp4", "orbit": "-20,5"},
               {"package": "spk.cpkg", "track": "a.csv", "output": "d.mp4", "view": "face"},
               {"package": "spk.cpkg", "track": "a.csv", "output": "e.mp4", "orbit": [0, 95]}]
    path = tmp_path / "jobs.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in records))
    jobs = read_jobs(path)
    a, b, c = jobs.jobs
    assert (a.view, a.zoom, a.orbit) == ("full", 1.0, (0.0, 0.0))
    assert (b.view, b.zoom, b.orbit) == ("head", 2.0, (30.0, 10.0)) and c.orbit == (-20.0, 5.0)
    assert [r.line for r in jobs.rejected] == [4, 5]
    assert "view: expected one of head, upper, full, found 'face'" in jobs.rejected[0].error
    assert "orbit:" in jobs.rejected[1].error and "PITCH within +-80" in jobs.rejected[1].error
    # batch --view head: the default of jobs that do not say; a job's own field wins.
    a, b, c = read_jobs(path, framing={"view": "head", "zoom": 1.2}).jobs
    assert (a.view, a.zoom, b.zoom, c.view) == ("head", 1.2, 2.0, "head")
    # the default framing is not hashed (older summaries stay current), any other is
    digests = FileDigests()
    plain = read_jobs(path).jobs[0]
    assert "view" not in plain.settings() and "view" in read_jobs(path, framing={"view": "head"}).jobs[0].settings()
    assert input_hash(plain, digests, version="1") != input_hash(
        read_jobs(path, framing={"view": "head"}).jobs[0], digests, version="1")


def test_batch_takes_the_example_speaker_by_name(tmp_path):
    from runtime.package import EXAMPLE, package_file

    (tmp_path / "a.csv").write_text("time,jaw_open\n0,0\n0.4,1\n")
    path = tmp_path / "jobs.jsonl"
    path.write_text(json.dumps({"package": "example", "track": "a.csv", "output": "a.mp4"}) + "\n")
    (job,) = read_jobs(path).jobs
    assert job.package == package_file(EXAMPLE)
