"""Speech: alignment accuracy against the synthesiser's own timings, and real-time factors.

For each sentence, ``say``'s synthesis (eSpeak NG, phoneme events -> the truth) is written to WAV
and read back as ``lipsync`` reads any recording (PyAV, 16 kHz mono); PocketSphinx aligns the
same text to it. Phone-boundary error: |aligned start - true start| over the phones matched by
edit distance (:mod:`speech.evaluate`). Beside it, the even-spacing baseline a user without an
aligner would pick: the transcript's dictionary phones spread evenly over the speech that the
audio's energy shows. Real-time factors: seconds of work per second of audio, synthesis and
alignment (both passes, audio decoding included), measured in this one run.

(Named speech_alignment, not speech: run as a script, a file speech.py would shadow the package.)

Usage::

    python benchmarks/speech_alignment.py                # 12 sentences at 175 wpm
    python benchmarks/speech_alignment.py --rate 140 --rate 250

Done means: median boundary error <= 20 ms and 90th percentile <= 50 ms over >= 10 sentences.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np

from speech.align import Aligner, transcript_words
from speech.audio import read_audio, speech_extent, write_wav
from speech.espeak import synthesise
from speech.evaluate import boundary_errors, even_spacing

from _common import SENTENCES



def run(rate, folder):
    aligner = Aligner()
    errors, baseline = [], []
    audio_seconds = synth_seconds = align_seconds = 0.0
    for i, text in enumerate(SENTENCES):
        started = time.perf_counter()
        synthesis = synthesise(text, rate=rate)
        synth_seconds += time.perf_counter() - started
        path = Path(folder) / f"s{i}.wav"
        write_wav(path, synthesis.samples, synthesis.sample_rate)
        started = time.perf_counter()
        audio = read_audio(path)
        phones = aligner.align(audio, text)
        align_seconds += time.perf_counter() - started
        audio_seconds += synthesis.duration
        errors += list(boundary_errors(synthesis.phones, phones))
        onset, offset = speech_extent(audio.samples, audio.rate)
        dictionary = [p for w in transcript_words(text) for p in aligner.pronunciation(w)]
        baseline += list(boundary_errors(synthesis.phones, even_spacing(dictionary, onset, offset)))
    errors, baseline = np.array(errors) * 1000, np.array(baseline) * 1000
    return {
        "rate_wpm": rate, "sentences": len(SENTENCES), "boundaries": int(errors.size),
        "audio_s": round(audio_seconds, 2),
        "aligned_median_ms": round(float(np.median(errors)), 1),
        "aligned_p90_ms": round(float(np.percentile(errors, 90)), 1),
        "even_spacing_median_ms": round(float(np.median(baseline)), 1),
        "even_spacing_p90_ms": round(float(np.percentile(baseline, 90)), 1),
        "synthesis_rtf": round(synth_seconds / audio_seconds, 4),
        "alignment_rtf": round(align_seconds / audio_seconds, 4),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rate", type=int, action="append", help="speaking rate(s), words per minute")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="speech-bench-") as folder:
        for rate in args.rate or [175]:
            print(json.dumps(run(rate, folder)))


if __name__ == "__main__":
    main()
