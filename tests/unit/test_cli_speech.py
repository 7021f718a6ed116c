"""``talkinghead lipsync`` to tracks and timings, and the one-line errors of ``say`` and ``lipsync``."""

import warnings

import numpy as np
import pytest

from runtime.lipsync.phonemes import read_phonemes
from runtime.tracks import read_track
from speech.audio import write_wav
from speech.espeak import synthesise
from talkinghead.cli import main

TEXT = "Bob bought a bottle of milk."


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    synthesis = synthesise(TEXT)
    path = tmp_path_factory.mktemp("speech") / "bob.wav"
    write_wav(path, synthesis.samples, synthesis.sample_rate)
    return path, synthesis


def test_lipsync_writes_track_and_timings(tmp_path, recording):
    path, synthesis = recording
    track, timings = tmp_path / "bob.csv", tmp_path / "bob.tsv"
    assert main(["lipsync", str(path), "--text", TEXT, "-o", str(track), "--timings", str(timings), "-q"]) == 0
    segments = read_phonemes(timings)
    assert [s.phoneme for s in segments if s.phoneme != "sil"][:4] == ["b", "aa", "b", "b"]
    values = read_track(track)
    assert values.duration >= synthesis.duration
    lip_open = values.column("lip_open")
    for s in segments:
        if s.viseme == "bilabial":
            assert lip_open[int(round((s.start + s.end) / 2 * 25))] < -0.5, s


def test_lipsync_transcript_file_and_no_transcript(tmp_path, recording, capsys):
    path, _ = recording
    transcript = tmp_path / "words.txt"
    transcript.write_text(TEXT + "\n")
    out = tmp_path / "a.json"
    assert main(["lipsync", str(path), "--transcript", str(transcript), "-o", str(out), "-q"]) == 0
    assert out.is_file()
    out2 = tmp_path / "b.csv"
    with warnings.catch_warnings():
        warnings.simplefilter("always")  # the CLI prints warnings as one line on stderr
        assert main(["lipsync", str(path), "-o", str(out2), "-q"]) == 0
    assert "warning: no transcript" in capsys.readouterr().err and out2.is_file()


@pytest.mark.parametrize("argv, words", [
    (["say", "?!", "-o", "{tmp}/x.mp4"], "no speakable words"),
    (["say", "hello", "-o", "{tmp}/x.avi"], "expected a video"),
    (["say", "hello", "--voice", "xx-nowhere", "-o", "{tmp}/x.mp4"], "no such voice"),
    (["say", "hello", "-o", "{tmp}/nowhere/x.mp4"], "does not exist"),
    (["lipsync", "{tmp}/silent.wav", "--text", "hello", "-o", "{tmp}/x.csv"], "silent"),
    (["lipsync", "{tmp}/notes.wav", "--text", "hello", "-o", "{tmp}/x.csv"], "cannot read as audio"),
    (["lipsync", "{tmp}/missing.wav", "--text", "hello", "-o", "{tmp}/x.csv"], "no such audio file"),
    (["lipsync", "{rec}", "--text", "Bob " * 40, "-o", "{tmp}/x.csv"], "word"),
    (["lipsync", "{rec}", "--text", "Bob bought", "-o", "{tmp}/x.csv"], "does not account for the speech"),
    (["lipsync", "{rec}", "--text", "!!", "-o", "{tmp}/x.csv"], "no speakable words"),
    (["say", "hello", "-o", "{tmp}/x.mp4", "--timings", "{tmp}/folder.tsv"], "expected a file name, found a folder"),
    (["say", "hello", "-o", "{tmp}/x.mp4", "--timings", "{tmp}/t.tsv", "--size", "17x17"], "even width and height"),
    (["say", "hello", "-o", "{tmp}/x.mp4", "--max-frames", "3"], "over the limit of 3"),
    (["lipsync", "{rec}", "--text", TEXT, "-o", "{tmp}/x.csv", "--timings", "{tmp}/x.csv"], "name the same file"),
    (["lipsync", "{rec}", "--text", TEXT, "-o", "{tmp}/x.fap", "--max-frames", "3"], "over the limit of 3"),
])
def test_errors_are_one_line_exit_2_and_leave_nothing(tmp_path, recording, capsys, argv, words):
    write_wav(tmp_path / "silent.wav", np.zeros(8000, np.int16), 16000)
    (tmp_path / "notes.wav").write_text("not audio\n")
    (tmp_path / "folder.tsv").mkdir()
    before = set(tmp_path.iterdir())
    argv = [a.format(tmp=tmp_path, rec=recording[0]) for a in argv]
    assert main(argv + ["-q"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and words in err[0], err
    assert set(tmp_path.iterdir()) == before  # no partial output, no temporary file left
