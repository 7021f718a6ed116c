"""PocketSphinx at phone level: forced alignment of a transcript, phone recognition without one.

Forced alignment (:meth:`Aligner.align`) is PocketSphinx 5's two-pass sub-word alignment with
its US English acoustic model (16 kHz, 100 frames/s): the transcript's words, pronounced as the
CMU dictionary says (or, for a word it lacks, as eSpeak NG's letter-to-sound rules say), are
first aligned as words (``set_align_text``), then re-aligned at phone and state level
(``set_alignment``). Optional silences between words come from PocketSphinx.

Frame to time: PocketSphinx reports a phone's first frame ``i``; frame ``i`` analyses the
25.6 ms window starting at ``10 i`` ms, centred at ``10 i + 12.8`` ms, so the boundary between
frames ``i - 1`` and ``i`` lies midway between their centres, at ``10 i + 7.8`` ms. Times are
reported there (:data:`FRAME_OFFSET`).

Phone recognition (:meth:`Aligner.recognise`) decodes the audio with PocketSphinx's phone loop
and its phone bigram model (``en-us-phone.lm.bin``): no words, so it is less accurate, but it
needs nothing but the audio.

Audio goes in as mono int16 at 16 kHz (:func:`speech.audio.read_audio` makes it), in blocks of
:data:`_BLOCK` seconds so a long recording reports progress.
"""

from __future__ import annotations

import functools
import re

import numpy as np

from .audio import ALIGNER_RATE, frame_energy_db, speech_extent
from .errors import AlignmentError, EngineError, TextError
from .espeak import append_phone
from .phoneset import ARPABET, SILENCE, to_cmu

__all__ = ["Aligner", "FRAME_OFFSET", "MAX_UNCOVERED", "MIN_PHONE_FRAMES", "transcript_words"]

_FRAME = 0.010  # s per PocketSphinx frame (frate 100)
_WINDOW = 0.025625  # s, PocketSphinx's analysis window (wlen)
#: Seconds from a phone's first frame index (times 10 ms) to its boundary in the audio.
FRAME_OFFSET = _WINDOW / 2 - _FRAME / 2
#: Frames a phone lasts at least (three HMM states, one frame each).
MIN_PHONE_FRAMES = 3
_BLOCK = 1.0  # s of audio per process_raw call
#: Seconds of audio per phone-level pass at most (cut at pauses between words): PocketSphinx's
#: state alignment holds memory for the whole utterance, ~2 MB a second and faster than linear.
_PIECE = 30.0
_PIECE_MARGIN = 5  # frames of a pause kept at each end of a piece
#: Most of the speech may not align to silence: above this share of the loud frames, words are
#: missing from the transcript.
MAX_UNCOVERED = 0.3
_LOUD_BELOW_PEAK_DB = 25.0  # a frame within this many dB of the loudest is loud (surely speech)
_SILENCES = {"<sil>", "<s>", "</s>", "sil", "SIL", "+NSN+", "+SPN+", "+BREATH+", "+COUGH+", "+NOISE+"}
_WORD = re.compile(r"[\w']+")


def transcript_words(text):
    """The words of a transcript: lower case, letters, digits and inner apostrophes.

    Parameters
    ----------
    text : str

    Returns
    -------
    list of str
    """
    words = []
    for token in _WORD.findall(text.lower()):
        token = token.strip("'_")
        if token:
            words.append(token)
    return words


@functools.lru_cache(maxsize=1)
def _phone_lm():
    import pocketsphinx

    return pocketsphinx.get_model_path("en-us/en-us-phone.lm.bin")


class Aligner:
    """A PocketSphinx decoder with the US English model, for alignment and phone recognition.

    Parameters
    ----------
    voice : str
        eSpeak NG voice for the letter-to-sound of words the dictionary lacks.
    """

    def __init__(self, *, voice="en-us"):
        try:
            import pocketsphinx
        except ImportError:
            raise EngineError("PocketSphinx is not installed: pip install 'pocketsphinx>=5'") from None
        self._ps = pocketsphinx
        self.voice = voice
        # No bestpath: its lattice search can end on a one-frame </s> that the phone-level
        # alignment then cannot reach (PocketSphinx's own aligner turns it off too).
        # Wider beams than recognition's defaults (1e-48): an alignment has one path to keep,
        # and with live cepstral mean normalisation the first second can score badly enough
        # for the default beam to prune it (slow synthetic speech did).
        self._decoder = pocketsphinx.Decoder(lm=None, loglevel="FATAL", bestpath=False, beam=1e-80, pbeam=1e-80,
                                             wbeam=1e-60)
        self.added = {}  # word -> ARPAbet phones from letter-to-sound

    # ------------------------------------------------------------------------------ helpers

    def pronunciation(self, word):
        """ARPAbet phones of a word: the CMU dictionary's, else eSpeak NG's letter-to-sound.

        Raises
        ------
        TextError
            Neither has a pronunciation.
        """
        found = self._decoder.lookup_word(word)
        if found:
            return tuple(p.lower() for p in found.split())
        if word not in self.added:
            from .espeak import letter_to_sound

            phones = tuple(to_cmu(p) for p in letter_to_sound(word, voice=self.voice) if to_cmu(p) in ARPABET)
            if not phones:
                raise TextError(f"word {word!r}: no pronunciation (not in the dictionary, and eSpeak NG's "
                                f"letter-to-sound found no phones)")
            self._decoder.add_word(word, " ".join(p.upper() for p in phones), True)
            self.added[word] = phones
        return self.added[word]

    def _decode(self, pcm, progress, done, total):
        """One pass over the audio in blocks; returns the frames processed."""
        block = int(_BLOCK * ALIGNER_RATE)
        decoder = self._decoder
        decoder.start_utt()
        for start in range(0, len(pcm), block):
            decoder.process_raw(pcm[start : start + block].tobytes(), False, False)
            if progress is not None:
                progress(done + min(start + block, len(pcm)), total)
        decoder.end_utt()

    @staticmethod
    def _pcm(audio):
        if audio.rate != ALIGNER_RATE:
            raise ValueError(f"audio at {audio.rate} Hz: the aligner needs {ALIGNER_RATE} Hz (read_audio makes it)")
        return np.ascontiguousarray(audio.samples, dtype=np.int16)

    @staticmethod
    def _contiguous(entries, duration):
        """TimedPhones from (start frame, frames, name), silence filling gaps up to ``duration``."""
        phones = []

        def add(start, end, phone):
            append_phone(phones, max(start, phones[-1].end if phones else 0.0), min(end, duration), phone)

        for first, frames, name in entries:
            start = 0.0 if first == 0 else first * _FRAME + FRAME_OFFSET
            end = (first + frames) * _FRAME + FRAME_OFFSET
            phone = SILENCE if name in _SILENCES else name.lower()
            if phones and start > phones[-1].end:
                add(phones[-1].end, start, SILENCE)
            add(start, end, phone)
        if not phones or phones[-1].end < duration:
            add(phones[-1].end if phones else 0.0, duration, SILENCE)
        return tuple(phones)

    # ------------------------------------------------------------------------------ public

    def align(self, audio, text, *, progress=None, where="audio", text_where=None):
        """Phone timings of ``text`` spoken in ``audio``.

        Parameters
        ----------
        audio : speech.audio.Audio
            Mono int16 at 16 kHz.
        text : str
            The transcript (punctuation ignored; numbers read out by eSpeak NG).
        progress : callable, optional
            ``progress(done, total)`` in samples over both passes.
        where : str
            Name of the audio in error messages (its file name).
        text_where : str, optional
            Name of the transcript in error messages (its file name, for ``--transcript FILE``).

        Returns
        -------
        tuple of TimedPhone
            Contiguous from 0 to the end of the audio, ``sil`` between words where the speaker
            paused and at both ends.

        Raises
        ------
        TextError
            No words, or a word with no pronunciation.
        AlignmentError
            The words do not fit the audio (says from which word on) or PocketSphinx found no
            alignment.
        """
        words = transcript_words(text)
        if not words:
            named = f"transcript {text[:40]!r}" if text_where is None else f"{text_where}: transcript"
            if not text.strip():
                raise TextError(f"{named}: the transcript is empty (expected the words spoken in {where})")
            raise TextError(f"{named}: no speakable words (expected letters or digits)")
        pronunciations = [self.pronunciation(w) for w in words]
        pcm = self._pcm(audio)
        self._check_fits(audio, words, pronunciations, where)
        total = 2 * len(pcm)
        decoder = self._decoder
        decoder.set_align_text(" ".join(words))
        self._decode(pcm, progress, 0, total)
        if not self._complete(words):
            raise AlignmentError(self._failure(audio, words, where))
        pieces = self._pieces(len(words), len(pcm)) if len(pcm) > _PIECE * ALIGNER_RATE else None
        entries = self._align_pieces(pcm, words, pieces, progress, total) if pieces else None
        if entries is None:  # one piece, or a piece PocketSphinx would not align alone
            entries = self._phone_pass(pcm, progress, len(pcm), total, where)
        if not entries:
            raise AlignmentError(self._failure(audio, words, where))
        phones = self._contiguous(entries, audio.duration)
        self._check_speech_covered(audio, phones, where)
        return phones

    def _phone_pass(self, pcm, progress, done, total, where, offset=0):
        """The phone pass after a complete word pass: (first frame + offset, frames, phone) entries."""
        decoder = self._decoder
        decoder.set_alignment()
        try:
            self._decode(pcm, progress, done, total)
        except RuntimeError:
            raise AlignmentError(f"{where}: PocketSphinx found no phone alignment for the words it aligned") from None
        alignment = decoder.get_alignment()
        if alignment is None:
            return []
        return [(p.start + offset, p.duration, p.name) for p in alignment.phones()]

    def _pieces(self, n_words, n_samples):
        """Cuts of the word pass into pieces of at most :data:`_PIECE` s where pauses allow:
        ``[(first word, stop word, first frame, stop frame)]``, cut in the middle of the last pause
        that keeps a piece within the limit (a stretch without a pause stays whole). A piece keeps
        :data:`_PIECE_MARGIN` frames of the pause at each cut, the rest of it is silence: a
        piece's first phone could otherwise reach back over the pause. None when there is only
        one piece."""
        words = [(s.word, s.start_frame, s.end_frame + 1) for s in self._decoder.seg()
                 if s.word not in _SILENCES and not s.word.startswith("<")]
        words = [(w.split("(")[0], a, b) for w, a, b in words]
        if len(words) != n_words:
            return None
        limit = int(_PIECE / _FRAME)
        end_frame = n_samples // int(_FRAME * ALIGNER_RATE)
        pieces, first, start = [], 0, 0
        pause = None  # (word after it, end of the piece before, start of the piece after): where to cut
        for i in range(1, n_words + 1):
            stop = end_frame if i == n_words else words[i - 1][2]
            if stop - start > limit and pause is not None and pause[0] > first:
                pieces.append((first, pause[0], start, pause[1]))  # cut at the last pause that fits
                first, start = pause[0], pause[2]
            gap = 0 if i == n_words else words[i][1] - words[i - 1][2]
            if gap > 0:  # a pause between words i-1 and i: each piece keeps a little of it
                keep = min(_PIECE_MARGIN, gap // 2)
                pause = (i, words[i - 1][2] + keep, words[i][1] - keep)
        pieces.append((first, n_words, start, end_frame))
        return pieces if len(pieces) > 1 else None

    def _align_pieces(self, pcm, words, pieces, progress, total):
        """Phone entries of each piece aligned alone (memory bounded by the piece); None if one fails."""
        hop = int(_FRAME * ALIGNER_RATE)
        decoder = self._decoder
        entries = []
        for first, stop, start, end in pieces:
            part = pcm[start * hop: end * hop]
            decoder.set_align_text(" ".join(words[first:stop]))
            self._decode(part, None, 0, 0)
            if not self._complete(words[first:stop]):
                return None
            try:
                found = self._phone_pass(part, None, 0, 0, "", offset=start)
            except AlignmentError:
                return None
            if not found:
                return None
            entries += found
            if progress is not None:
                progress(len(pcm) + end * hop if end * hop < len(pcm) else total, total)
        return entries

    def recognise(self, audio, *, progress=None):
        """Phone timings of ``audio`` without a transcript (PocketSphinx's phone loop).

        Parameters
        ----------
        audio : speech.audio.Audio
            Mono int16 at 16 kHz.
        progress : callable, optional
            ``progress(done, total)`` in samples.

        Returns
        -------
        tuple of TimedPhone
        """
        pcm = self._pcm(audio)
        decoder = self._decoder
        if not getattr(self, "_allphone", False):
            decoder.add_allphone_file("allphone", _phone_lm())
            self._allphone = True
        decoder.activate_search("allphone")
        self._decode(pcm, progress, 0, len(pcm))
        entries = [(s.start_frame, s.end_frame - s.start_frame + 1, s.word) for s in decoder.seg()]
        return self._contiguous(entries, audio.duration)

    # ------------------------------------------------------------------------------ failures

    def _complete(self, words):
        """Whether the word pass aligned every word (PocketSphinx may stop early)."""
        hyp = self._decoder.hyp()
        return hyp is not None and hyp.hypstr.split() == words

    def _check_fits(self, audio, words, pronunciations, where):
        """Raise if the speech in ``audio`` is too short for the words' phones (3 frames each)."""
        onset, offset = speech_extent(audio.samples, audio.rate)
        available = int((offset - onset) / _FRAME) + 2 * int(0.05 / _FRAME)  # some slack at both ends
        needed = 0
        for i, phones in enumerate(pronunciations):
            needed += MIN_PHONE_FRAMES * len(phones)
            if needed > available:
                raise AlignmentError(
                    f"{where}: the transcript does not fit the audio: its {offset - onset:.2f} s of speech "
                    f"hold at most {available // MIN_PHONE_FRAMES} phones, and the words run out of time at "
                    f"word {i + 1} of {len(words)} ({words[i]!r})")

    @staticmethod
    def _check_speech_covered(audio, phones, where):
        """Raise when most of the speech (by energy) aligned to silence: words are missing."""
        energy = frame_energy_db(audio.samples, audio.rate)
        loud = energy > energy.max() - _LOUD_BELOW_PEAK_DB
        silent = np.zeros(loud.shape, bool)
        for p in phones:
            if p.phone == SILENCE:
                silent[int(round(p.start / _FRAME)) : int(round(p.end / _FRAME))] = True
        uncovered = loud & silent
        share = uncovered.sum() / max(1, loud.sum())
        if share > MAX_UNCOVERED:
            # The longest stretch of loud frames left to silence says where.
            runs, best, start = [], (0, 0), None
            for i, flag in enumerate(np.append(uncovered, False)):
                if flag and start is None:
                    start = i
                elif not flag and start is not None:
                    runs.append((i - start, start))
                    start = None
            length, first = max(runs) if runs else best
            raise AlignmentError(
                f"{where}: the transcript does not account for the speech: {share:.0%} of the loud frames align "
                f"to silence, the longest stretch at {first * _FRAME:.2f}-{(first + length) * _FRAME:.2f} s "
                f"(is the transcript complete?)")

    def _failure(self, audio, words, where):
        """The message for an alignment PocketSphinx gave up on: the longest prefix that aligns."""
        lo, hi = 0, len(words)  # invariant: words[:lo] aligns (vacuously for 0), words[:hi + 1] does not
        pcm = self._pcm(audio)
        decoder = self._decoder
        while lo < hi:
            mid = (lo + hi + 1) // 2
            decoder.set_align_text(" ".join(words[:mid]))
            self._decode(pcm, None, 0, 0)
            if self._complete(words[:mid]):
                lo = mid
            else:
                hi = mid - 1
        if lo >= len(words):
            return f"{where}: PocketSphinx found no phone alignment for the transcript"
        return (f"{where}: the transcript cannot be aligned to the audio from word {lo + 1} of {len(words)} "
                f"({words[lo]!r}) on")
