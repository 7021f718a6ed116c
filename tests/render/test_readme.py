"""The README's quick start runs as written, in a fresh folder, one command after another."""

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def quick_start_commands():
    """The indented command block under '## Quick start', continuation lines joined."""
    text = (ROOT / "README.md").read_text()
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"\n\n((?:    .*\n)+)", section).group(1)
    joined = re.sub(r"\\\n\s*", " ", block)
    return [line.strip() for line in joined.splitlines() if line.strip()]


def test_the_quick_start_block_is_found():
    commands = quick_start_commands()
    assert commands[0].startswith(".venv/bin/talkinghead phantom") and len(commands) >= 8


@pytest.mark.render
def test_every_quick_start_command_runs(tmp_path):
    venv_bin = Path(sys.executable).parent
    for command in quick_start_commands():
        words = shlex.split(command, comments=True)
        assert words[0] == ".venv/bin/talkinghead", command
        words[0] = str(venv_bin / "talkinghead")
        result = subprocess.run(words, cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert result.returncode == 0, f"{command}\n{result.stderr}"
        assert "Traceback" not in result.stderr, command
    for name in ("speaker.cpkg", "open.png", "say.mp4", "speech.wav", "speech.tsv", "track.csv", "talk.mp4",
                 "lipsync.mp4", "aligned.csv", "speech.fap", "fap.mp4"):
        assert (tmp_path / name).stat().st_size > 0, name

