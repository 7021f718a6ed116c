"""eSpeak NG through its C API (ctypes): speech with the synthesiser's own phoneme timings.

The library is the one the ``espeakng-loader`` wheel bundles with its data (eSpeak NG 1.52),
else the system's ``libespeak-ng.so.1`` (Debian's ``libespeak-ng1`` + ``espeak-ng-data``).
It is initialised once per process in synchronous mode with phoneme events in IPA:
``espeak_Synth`` then calls back with each block of 16-bit samples and the events inside it,
and a phoneme event's ``sample`` field is the sample index where that phoneme starts in the
utterance (eSpeak NG counts it while generating the waveform, so the timings are the
synthesiser's own, not estimated). A phoneme lasts until the next phoneme event; an event with
an empty name is a pause.

eSpeak NG keeps one global state; a lock serialises every call into it.

The API used (``speak_lib.h``): ``espeak_Initialize``, ``espeak_SetVoiceByName``,
``espeak_SetParameter`` (``espeakRATE``), ``espeak_SetSynthCallback``, ``espeak_Synth``,
``espeak_TextToPhonemes`` (letter-to-sound, IPA with a separator).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import difflib
import functools
import itertools
import threading
from dataclasses import dataclass

import numpy as np

from .errors import EngineError, TextError, VoiceError
from .phoneset import SILENCE, ipa_to_arpabet

__all__ = ["MAX_RATE", "MIN_RATE", "Synthesis", "TimedPhone", "letter_to_sound", "synthesise"]

MIN_RATE, MAX_RATE = 80, 450  # words per minute eSpeak NG accepts

# speak_lib.h constants.
_AUDIO_OUTPUT_SYNCHRONOUS = 2
_INITIALIZE_PHONEME_EVENTS = 0x0001
_INITIALIZE_PHONEME_IPA = 0x0002
_INITIALIZE_DONT_EXIT = 0x8000
_CHARS_UTF8 = 1
_POS_CHARACTER = 1
_EVENT_LIST_TERMINATED = 0
_EVENT_PHONEME = 7
_RATE = 1
_PHONEMES_IPA = 0x02
_EE_OK = 0

_LOCK = threading.RLock()


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    """``espeak_EVENT``."""

    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


@dataclass(frozen=True)
class TimedPhone:
    """One phone: ``start`` and ``end`` in seconds, ``phone`` ARPAbet lower case or ``sil``."""

    start: float
    end: float
    phone: str


def append_phone(phones, start, end, phone):
    """Append a phone to a contiguous list; an empty one is dropped, silence joins silence."""
    if end <= start:
        return
    if phones and phones[-1].phone == phone == SILENCE:
        phones[-1] = TimedPhone(phones[-1].start, end, SILENCE)
    else:
        phones.append(TimedPhone(start, end, phone))


@dataclass(frozen=True, eq=False)
class Synthesis:
    """Synthesised speech.

    Attributes
    ----------
    samples : (N,) int16
        Mono PCM.
    sample_rate : int
        Hz (22050 for eSpeak NG's voices).
    phones : tuple of TimedPhone
        Contiguous from 0 to ``N / sample_rate``: every phone eSpeak NG spoke, ``sil`` for
        its pauses and the silence at both ends.
    events : tuple of (int, str)
        The raw phoneme events: (sample index, IPA name), for inspection.
    """

    samples: np.ndarray
    sample_rate: int
    phones: tuple
    events: tuple

    @property
    def duration(self):
        """Seconds of audio."""
        return len(self.samples) / self.sample_rate


def _locate():
    """(library path, data path or None)."""
    try:
        import espeakng_loader
    except ImportError:
        path = ctypes.util.find_library("espeak-ng")
        if path is None:
            raise EngineError("eSpeak NG is not installed: pip install espeakng-loader, or apt-get install "
                              "libespeak-ng1 espeak-ng-data") from None
        return path, None
    return espeakng_loader.get_library_path(), espeakng_loader.get_data_path()


@functools.lru_cache(maxsize=None)
def _engine():
    """The loaded, initialised library and its output sample rate."""
    path, data = _locate()
    try:
        lib = ctypes.CDLL(path)
    except OSError as error:
        raise EngineError(f"{path}: cannot load eSpeak NG: {error}") from None
    lib.espeak_Initialize.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_char_p, ctypes.c_int]
    lib.espeak_Initialize.restype = ctypes.c_int
    lib.espeak_SetVoiceByName.argtypes = [ctypes.c_char_p]
    lib.espeak_SetVoiceByName.restype = ctypes.c_int
    lib.espeak_SetParameter.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.c_int]
    lib.espeak_SetParameter.restype = ctypes.c_int
    lib.espeak_SetSynthCallback.argtypes = [_CALLBACK]
    lib.espeak_SetSynthCallback.restype = None
    lib.espeak_Synth.argtypes = [ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint, ctypes.c_int, ctypes.c_uint,
                                 ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p]
    lib.espeak_Synth.restype = ctypes.c_int
    lib.espeak_TextToPhonemes.argtypes = [ctypes.POINTER(ctypes.c_char_p), ctypes.c_int, ctypes.c_int]
    lib.espeak_TextToPhonemes.restype = ctypes.c_char_p
    options = _INITIALIZE_PHONEME_EVENTS | _INITIALIZE_PHONEME_IPA | _INITIALIZE_DONT_EXIT
    rate = lib.espeak_Initialize(_AUDIO_OUTPUT_SYNCHRONOUS, 0, None if data is None else data.encode(), options)
    if rate <= 0:
        raise EngineError(f"{path}: eSpeak NG failed to initialise (data {data or 'system default'})")
    return lib, rate


class _Voice(ctypes.Structure):
    """eSpeak NG's ``espeak_VOICE`` (speak_lib.h): the fields before ``score`` are all we read."""

    _fields_ = [("name", ctypes.c_char_p), ("languages", ctypes.c_void_p), ("identifier", ctypes.c_char_p),
                ("gender", ctypes.c_ubyte), ("age", ctypes.c_ubyte), ("variant", ctypes.c_ubyte),
                ("xx1", ctypes.c_ubyte), ("score", ctypes.c_int), ("spare", ctypes.c_void_p)]


def voice_languages():
    """The language names of the installed eSpeak NG voices (``en-us``, ``de``, ...), sorted.

    Read from the library itself (``espeak_ListVoices``), so no ``espeak-ng`` program is needed.
    """
    lib, _ = _engine()
    lib.espeak_ListVoices.argtypes = [ctypes.c_void_p]
    lib.espeak_ListVoices.restype = ctypes.POINTER(ctypes.POINTER(_Voice))
    voices = lib.espeak_ListVoices(None)
    names = set()
    for i in itertools.count():
        if not voices[i]:
            break
        # "languages": a priority byte, a NUL-terminated name, ... ending in a 0 byte.
        address, at = voices[i].contents.languages, 0
        while address and ctypes.string_at(address + at, 1) != b"\0":
            name = ctypes.string_at(address + at + 1)
            names.add(name.decode("ascii", "replace"))
            at += 2 + len(name)
    return sorted(n for n in names if n)


def _set_voice(lib, voice):
    if not voice or lib.espeak_SetVoiceByName(voice.encode()) != _EE_OK:
        try:
            known = voice_languages()
        except (OSError, ValueError):
            known = []
        close = difflib.get_close_matches(str(voice).lower(), known, n=8, cutoff=0.5) if known else []
        # A language is not always a voice name the library takes: suggest only those it does.
        close = [name for name in close if lib.espeak_SetVoiceByName(name.encode()) == _EE_OK][:4]
        hint = f"; the closest: {', '.join(close)}" if close else ""
        counted = f" (eSpeak NG has {len(known)} voices)" if known else ""
        raise VoiceError(f"voice {voice!r}: eSpeak NG has no such voice; expected a language such as en-us, en-gb, "
                         f"de, fr{counted}{hint}")


def _event_name(event):
    raw = bytes(event.id.string)  # 8 bytes, NUL-terminated only when shorter
    return raw.split(b"\0", 1)[0].decode("utf-8", "replace")


def _timed_phones(events, n_samples, rate):
    """Contiguous TimedPhones from (sample, IPA) phoneme events."""
    phones = []

    def add(start, end, phone):
        append_phone(phones, start, end, phone)

    bounds = [s for s, _ in events] + [n_samples]
    previous_end = 0
    for (start, name), end in zip(events, bounds[1:]):
        start, end = max(start, previous_end), max(end, start)
        arpabet = ipa_to_arpabet(name, strict=False) if name else ()
        if start > previous_end:
            add(previous_end / rate, start / rate, SILENCE)
        if not name:
            add(start / rate, end / rate, SILENCE)
        elif not arpabet:
            # A glottal stop (or a symbol with no English phone): its time belongs to the phone before it.
            if phones:
                phones[-1] = TimedPhone(phones[-1].start, end / rate, phones[-1].phone)
            else:
                add(start / rate, end / rate, SILENCE)
        else:
            # A multi-phone event (r-coloured vowel, syllabic consonant) is split evenly.
            step = (end - start) / len(arpabet)
            for i, phone in enumerate(arpabet):
                add((start + i * step) / rate, (start + (i + 1) * step) / rate, phone)
        previous_end = end
    if n_samples > previous_end:
        add(previous_end / rate, n_samples / rate, SILENCE)
    return tuple(phones)


def _shown(text):
    return repr(text if len(text) <= 40 else text[:37] + "...")


def synthesise(text, *, voice="en-us", rate=175, progress=None):
    """Speak ``text`` with eSpeak NG and return the audio with its phone timings.

    Parameters
    ----------
    text : str
        Plain text (UTF-8); punctuation gives pauses as eSpeak NG reads it.
    voice : str
        eSpeak NG voice name (``en-us``, ``en-gb``, ``de``, ...).
    rate : int
        Speaking rate in words per minute, ``MIN_RATE`` .. ``MAX_RATE``.
    progress : callable, optional
        Called as ``progress(done, total)`` with characters of ``text`` spoken so far.

    Returns
    -------
    Synthesis

    Raises
    ------
    TextError
        The text has no speakable words (no letter or digit, or no phoneme was spoken).
    VoiceError
        Unknown voice or rate out of range.
    EngineError
        eSpeak NG is missing.
    """
    if not MIN_RATE <= rate <= MAX_RATE:
        raise VoiceError(f"--rate: expected {MIN_RATE}..{MAX_RATE} words per minute, found {rate}")
    if not any(ch.isalnum() for ch in text):
        raise TextError(f"text {_shown(text)}: no speakable words (expected letters or digits)")
    data = text.encode("utf-8")
    chunks, events = [], []

    def on_audio(wav, n, event_list):
        if n > 0:
            chunks.append(np.ctypeslib.as_array(wav, (n,)).copy())
        i = 0
        while event_list[i].type != _EVENT_LIST_TERMINATED:
            event = event_list[i]
            if event.type == _EVENT_PHONEME:
                events.append((int(event.sample), _event_name(event)))
                if progress is not None:
                    progress(min(max(event.text_position, 0), len(text)), len(text))
            i += 1
        return 0

    callback = _CALLBACK(on_audio)  # kept alive until espeak_Synth returns
    with _LOCK:
        lib, sample_rate = _engine()
        _set_voice(lib, voice)
        lib.espeak_SetParameter(_RATE, int(rate), 0)
        lib.espeak_SetSynthCallback(callback)
        status = lib.espeak_Synth(data, len(data) + 1, 0, _POS_CHARACTER, 0, _CHARS_UTF8, None, None)
    if status != _EE_OK:
        raise EngineError(f"eSpeak NG could not synthesise the text (status {status})")
    samples = np.concatenate(chunks) if chunks else np.zeros(0, np.int16)
    phones = _timed_phones(events, len(samples), sample_rate)
    if not any(p.phone != SILENCE for p in phones):
        raise TextError(f"text {_shown(text)}: no speakable words")
    if progress is not None:
        progress(len(text), len(text))
    return Synthesis(samples=samples, sample_rate=sample_rate, phones=phones, events=tuple(events))


def letter_to_sound(word, *, voice="en-us"):
    """ARPAbet phones of a word by eSpeak NG's pronunciation rules (and its own dictionary).

    Parameters
    ----------
    word : str
        One word (numbers are read out: ``"42"`` -> forty-two).
    voice : str

    Returns
    -------
    tuple of str
        ARPAbet phones, lower case; empty if eSpeak NG found nothing to say.
    """
    with _LOCK:
        lib, _ = _engine()
        _set_voice(lib, voice)
        buffer = ctypes.c_char_p(word.encode("utf-8"))
        pointer = ctypes.pointer(buffer)
        parts = []
        # Each call returns one clause's phonemes and advances the pointer; NULL at the end.
        while pointer.contents.value:
            result = lib.espeak_TextToPhonemes(pointer, _CHARS_UTF8, _PHONEMES_IPA | (ord("_") << 8))
            if result:
                parts.append(result.decode("utf-8", "replace"))
    return tuple(p for part in parts for p in ipa_to_arpabet(part, strict=False))
