"""Speech subcommands: ``say`` (text to a talking video) and ``lipsync`` (a recording to a track).

``say`` speaks text with eSpeak NG, whose phoneme events give the timings; ``lipsync`` aligns a
recording to its transcript with PocketSphinx (or recognises its phones when there is none).
Both turn the timed phones into a coarticulated track (:mod:`runtime.lipsync.phonemes`, with the
contacts of :mod:`runtime.lipsync.contacts` on the package's mouth feature points) and write it, its
timings, and a video with the speech as its audio. Every output is written atomically, after
everything it depends on has worked: an error leaves no file behind.
"""

from __future__ import annotations

import os
import tempfile
import time
import warnings
from pathlib import Path

from runtime.errors import InputError

from . import options, playback
from .inputs import mouth_package, mpeg4_package, phones_track, playable_on
from .outputs import outputs_together

VIDEO_SUFFIXES = (".mp4", ".m4v", ".mov")
TRACK_SUFFIXES = (".csv", ".json")
TIMINGS_SUFFIXES = (".tsv", ".lab", ".txt")


class SpeechCommandError(InputError):
    """An output name or option combination ``say`` or ``lipsync`` cannot use."""


def _check_suffix(path, allowed, what):
    """Refuse an output before any work is done: wrong suffix, or a folder that is not there."""
    if path is None:
        return
    if path.suffix.lower() not in allowed:
        raise SpeechCommandError(f"{path}: expected {what} ({', '.join(allowed)}), found {path.suffix or 'no suffix'!r}")
    if not path.parent.is_dir():
        raise SpeechCommandError(f"{path}: the folder {path.parent} does not exist")
    if path.is_dir():
        raise SpeechCommandError(f"{path}: expected a file name, found a folder")
    if not os.access(path.parent, os.W_OK):
        raise SpeechCommandError(f"{path}: the folder {path.parent} is not writable")


def _check_arkit(args):
    """--arkit: a .csv, and a package calibrated against an ARKit rig (checked before any work)."""
    if args.arkit is None:
        return
    _check_suffix(args.arkit, (".csv",), "a Live Link Face CSV")
    from runtime.package import read_manifest

    calibration = read_manifest(args.package).get("calibration") if args.package is not None else None
    if calibration is None or calibration.get("scheme") != "arkit":
        found = "the phantom (no --package)" if args.package is None else \
            ("no calibration" if calibration is None else f"a {calibration.get('scheme')} calibration")
        raise SpeechCommandError(f"--arkit {args.arkit}: expected --package with a calibration against an ARKit rig "
                                 f"(talkinghead calibrate), found {found}")


def _utf8_text(text, where):
    """``text`` as given on the command line, refused if it is not UTF-8.

    A byte that is not UTF-8 in an argument reaches Python as a lone surrogate (``\\udcff`` for
    0xff), which no speech engine can encode: say which byte and where.
    """
    try:
        text.encode("utf-8")
    except UnicodeEncodeError as error:
        byte = ord(text[error.start]) - 0xDC00 if 0xDC80 <= ord(text[error.start]) <= 0xDCFF else None
        found = f"byte {byte:#04x}" if byte is not None else f"the lone surrogate U+{ord(text[error.start]):04X}"
        raise SpeechCommandError(f"{where}: expected UTF-8 text, found {found} at character {error.start}") from None
    return text


def _package(path, *, quiet):
    """The package to speak with (the phantom without --package) and its copy with mouth FDPs."""
    from runtime.package import load_package

    if path is None:
        from conformation.phantom.head import phantom_package
        from conformation.phantom.fdp import with_mpeg4

        package = with_mpeg4(phantom_package(0))
        return package, package
    package = load_package(path)
    return package, mouth_package(package, where=path, report=(lambda _: None) if quiet else print)


def _bar(quiet, total, desc, unit):
    from render.progress import progress_bar

    bar = progress_bar(total=total, desc=desc, unit=unit, quiet=quiet)
    state = {"done": 0}

    def update(done, _total):
        step = int(done) - state["done"]
        if step > 0:
            bar.update(step)
            state["done"] = int(done)

    return bar, update


def _write_outputs(args, phones, track, package, *, audio, duration, where, stage):
    """--track and --timings staged by ``stage``, then the video or track named by -o.

    Returns what was written, one line per file.
    """
    from runtime.lipsync.phonemes import write_phonemes
    from runtime.tracks import write_track

    written = []
    if getattr(args, "track", None) is not None:
        stage(args.track, lambda tmp: write_track(track, tmp))
        written.append(f"{args.track}: {track.n_samples} samples")
    if getattr(args, "arkit", None) is not None:
        from runtime.rigs.capture import write_weights

        stage(args.arkit, lambda tmp: write_weights(track, package, tmp, "arkit", where=str(args.package)))
        written.append(f"{args.arkit}: {track.n_samples} frames of ARKit weights (Live Link Face CSV)")
    if args.timings is not None:
        stage(args.timings, lambda tmp: write_phonemes(phones, tmp))
        silences = sum(1 for p in phones if p.phone == "sil")
        written.append(f"{args.timings}: {len(phones)} timed phones ({silences} of them silences)")
    suffix = args.output.suffix.lower()
    if suffix in VIDEO_SUFFIXES:
        result = playback.play(package, playable_on(track, package), args.output, fps=args.fps, view=options.view_of(args), audio=audio,
                               duration=duration, quiet=args.quiet, max_frames=args.max_frames)
        written.append(f"{args.output}: {result.frames} frames, {result.duration:.2f} s with {where} as audio")
    elif suffix in TRACK_SUFFIXES:
        write_track(track, args.output)
        written.append(f"{args.output}: {track.n_samples} samples, {track.duration:.2f} s")
    elif suffix == ".fap":
        from runtime.mpeg4.basis import track_to_faps, write_fap


        stream = track_to_faps(track, mpeg4_package(package), fps=args.fps, max_frames=args.max_frames)
        write_fap(stream, args.output)
        written.append(f"{args.output}: {stream.n_frames} FAP frames at {stream.fps:g} fps")
    return written


def _add_common(parser, *, outputs):
    parser.add_argument("--package", type=Path, help="conformation package (.cpkg); default: the phantom")
    parser.add_argument("-o", "--output", type=Path, required=True, help=outputs)
    parser.add_argument("--timings", type=Path, metavar="OUT.tsv",
                        help="also write the phone timings: 'start end phoneme' per line (seconds, ARPAbet, sil)")
    parser.add_argument("--arkit", type=Path, metavar="OUT.csv",
                        help="also write the track as ARKit weights, Live Link Face's CSV (a package calibrated\n"
                        "against an ARKit rig: talkinghead calibrate)")
    parser.add_argument("--fps", type=options.frame_rate, default=25.0, help="frames per second of the track/video")
    parser.add_argument("--no-blinks", dest="blinks", action="store_false",
                        help="no blinks or gaze shifts (by default the track blinks every 3-5 s, more at\n"
                             "phrase ends, and the eyes make small shifts: channels blink, gaze_yaw, gaze_pitch)")
    parser.add_argument("--blink-seed", type=int, default=0, metavar="N",
                        help="seed of the blinks and gaze shifts (the same seed, the same blinks; default 0)")
    options.add_max_frames(parser)
    options.add_view_options(parser)
    options.add_quiet(parser)


# ---------------------------------------------------------------------------------------------
# say


def register_say(subparsers, formatter):
    parser = subparsers.add_parser(
        "say",
        help="speak text with eSpeak NG and make the head say it (MP4 with the audio)",
        description="Synthesise TEXT with eSpeak NG; its phoneme events give the timings, the timings a\n"
        "coarticulated track, the track a video with the speech as its audio. E.g.\n"
        "  talkinghead say \"Bob's mother fed me a warm meal.\" -o say.mp4 --timings say.tsv",
        formatter_class=formatter,
    )
    parser.add_argument("text", help="what to say")
    parser.add_argument("--voice", default="en-us", help="eSpeak NG voice (en-us, en-gb, de, fr, ...)")
    parser.add_argument("--rate", type=int, default=175, help="speaking rate, words per minute (80..450)")
    parser.add_argument("--track", type=Path, metavar="OUT.csv", help="also write the track (.csv or .json)")
    parser.add_argument("--speech", type=Path, metavar="OUT.wav", help="also write the synthesised speech (.wav)")
    _add_common(parser, outputs="output video (.mp4)")
    parser.set_defaults(run=run_say, side_outputs=("timings", "track", "speech", "arkit"))


def run_say(args):
    from speech.audio import write_wav
    from speech.espeak import synthesise

    _check_suffix(args.output, VIDEO_SUFFIXES, "a video")
    _check_suffix(args.track, TRACK_SUFFIXES, "a track")
    _check_suffix(args.timings, TIMINGS_SUFFIXES, "a timings file")
    _check_suffix(args.speech, (".wav",), "a WAV file")
    _check_arkit(args)
    _utf8_text(args.text, "TEXT")
    started = time.perf_counter()
    bar, update = _bar(args.quiet, len(args.text), "speaking", "char")
    with bar:
        synthesis = synthesise(args.text, voice=args.voice, rate=args.rate, progress=update)
    package, track_package = _package(args.package, quiet=args.quiet)
    track = phones_track(synthesis.phones, package, track_package, args.fps, max_frames=args.max_frames,
                         blinks=args.blinks, blink_seed=args.blink_seed)
    with tempfile.TemporaryDirectory(prefix="talkinghead-say-") as tmp, outputs_together() as stage:
        wav = Path(tmp) / "speech.wav"
        write_wav(wav, synthesis.samples, synthesis.sample_rate)
        written = []
        if args.speech is not None:
            stage(args.speech, lambda out: write_wav(out, synthesis.samples, synthesis.sample_rate))
            written.append(f"{args.speech}: {synthesis.duration:.2f} s of speech at {synthesis.sample_rate} Hz")
        written += _write_outputs(args, synthesis.phones, track, package, audio=wav, duration=synthesis.duration,
                                  where="the speech", stage=stage)
    if not args.quiet:
        spoken = sum(1 for p in synthesis.phones if p.phone != "sil")
        print(f"said {spoken} phones in {synthesis.duration:.2f} s (eSpeak NG {args.voice}, {args.rate} wpm; "
              f"{time.perf_counter() - started:.1f} s)")
        for line in written:
            print(f"wrote {line}")


# ---------------------------------------------------------------------------------------------
# lipsync


def register_lipsync(subparsers, formatter):
    parser = subparsers.add_parser(
        "lipsync",
        help="align a recording to its words (PocketSphinx) and make a track or a video of it",
        description="Force-align the transcript to the recording at phone level with PocketSphinx (words\n"
        "the CMU dictionary lacks are pronounced by eSpeak NG's rules); without a transcript, recognise\n"
        "the phones (less accurate). SPEECH is any audio FFmpeg reads. OUTPUT: a track (.csv, .json),\n"
        "an MPEG-4 FAP stream (.fap) or a video (.mp4) with the recording as its audio. E.g.\n"
        "  talkinghead lipsync speech.wav --text \"Getting married is something...\" -o talk.mp4",
        formatter_class=formatter,
    )
    parser.add_argument("speech", type=Path, help="the recording (WAV, FLAC, MP3, M4A, ...)")
    source = parser.add_mutually_exclusive_group()
    source.add_argument("--text", help="the transcript")
    source.add_argument("--transcript", type=Path, metavar="FILE", help="the transcript, from a UTF-8 text file")
    _add_common(parser, outputs="track (.csv, .json), FAP stream (.fap) or video (.mp4)")
    parser.set_defaults(run=run_lipsync, side_outputs=("timings", "arkit"))


def _transcript(args):
    if args.transcript is None:
        return None if args.text is None else _utf8_text(args.text, "--text")
    try:
        return args.transcript.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as error:
        raise SpeechCommandError(f"{args.transcript}: expected UTF-8 text, found byte {error.object[error.start]:#04x} "
                                 f"at offset {error.start}") from None


def run_lipsync(args):
    from speech.align import Aligner
    from speech.audio import read_audio

    _check_suffix(args.output, VIDEO_SUFFIXES + TRACK_SUFFIXES + (".fap",), "a track, .fap or video")
    _check_suffix(args.timings, TIMINGS_SUFFIXES, "a timings file")
    _check_arkit(args)
    text = _transcript(args)
    started = time.perf_counter()
    audio = read_audio(args.speech)
    aligner = Aligner()
    bar, update = _bar(args.quiet, 2 * len(audio.samples) if text is not None else len(audio.samples),
                       "aligning" if text is not None else "recognising", "sample")
    with bar:
        if text is not None:
            phones = aligner.align(audio, text, progress=update, where=str(args.speech))
        else:
            warnings.warn("no transcript (--text or --transcript): recognising phones without words, which is "
                          "less accurate than aligning a transcript")
            phones = aligner.recognise(audio, progress=update)
    package, track_package = _package(args.package, quiet=args.quiet)
    track = phones_track(phones, package, track_package, args.fps, max_frames=args.max_frames,
                         blinks=args.blinks, blink_seed=args.blink_seed)
    with outputs_together() as stage:
        written = _write_outputs(args, phones, track, package, audio=args.speech, duration=audio.duration,
                                 where=str(args.speech), stage=stage)
    if not args.quiet:
        spoken = sum(1 for p in phones if p.phone != "sil")
        how = "aligned" if text is not None else "recognised"
        print(f"{how} {spoken} phones in {audio.duration:.2f} s of audio ({time.perf_counter() - started:.1f} s)")
        for line in written:
            print(f"wrote {line}")
