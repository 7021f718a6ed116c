"""Speech: eSpeak NG synthesis and its timings, audio decoding, PocketSphinx alignment."""

import wave

import av
import numpy as np
import pytest

from speech.align import Aligner, transcript_words
from speech.audio import ALIGNER_RATE, frame_energy_db, read_audio, speech_extent, write_wav
from speech.errors import AlignmentError, AudioError, TextError, VoiceError
from speech.espeak import letter_to_sound, synthesise
from speech.evaluate import boundary_errors, even_spacing, match_phones
from speech.phoneset import ARPABET, ipa_to_arpabet

SENTENCES = ("Please bring me a bowl of warm vegetable soup.", "My mother baked fresh bread for the whole family.",
             "Few people have ever seen a purple moose in Maine.")


@pytest.fixture(scope="module")
def aligner():
    return Aligner()


def _spoken(tmp_path, text, **options):
    synthesis = synthesise(text, **options)
    path = tmp_path / "speech.wav"
    write_wav(path, synthesis.samples, synthesis.sample_rate)
    return synthesis, read_audio(path)


def test_ipa_to_arpabet():
    assert ipa_to_arpabet("həlˈoʊ") == ("hh", "ax", "l", "ow")
    assert ipa_to_arpabet("w_ˈɔːɹ_m") == ("w", "ao", "r", "m")  # r-coloured vowel: vowel + r
    assert ipa_to_arpabet("b_ˈʌ_ʔ_n̩") == ("b", "ah", "ax", "n")  # glottal stop dropped, syllabic n
    assert ipa_to_arpabet("tʃ_ˈɜː_tʃ") == ("ch", "er", "ch")  # affricate by longest match
    with pytest.raises(KeyError, match="U\\+0298"):
        ipa_to_arpabet("ʘa")
    assert ipa_to_arpabet("ʘa", strict=False) == ("aa",)


def test_synthesis_timings_are_the_synthesisers_events():
    s = synthesise("Hello, Bob's mother fed me a warm meal.")
    assert s.sample_rate == 22050 and s.samples.dtype == np.int16
    phones = s.phones
    assert phones[0].start == 0.0 and phones[-1].end == pytest.approx(s.duration)
    for a, b in zip(phones, phones[1:]):
        assert a.end == pytest.approx(b.start)
    starts = {round(p.start * s.sample_rate) for p in phones}
    # Every named phoneme event starts a phone at exactly its sample.
    assert {sample for sample, name in s.events if name} <= starts
    spoken = [p.phone for p in phones if p.phone != "sil"]
    assert spoken[:4] == ["hh", "ax", "l", "ow"] and "m" in spoken and set(spoken) <= set(ARPABET) | {"ax", "ix"}
    # The comma is a pause: a silence of at least 50 ms after "hello", and quiet in the audio.
    pause = next(p for p in phones[2:] if p.phone == "sil")
    assert pause.end - pause.start > 0.05
    x = s.samples.astype(np.float64)
    loud = np.sqrt(np.mean(x[int(phones[4].start * 22050) : int(phones[4].end * 22050)] ** 2))  # the "ow"
    quiet = np.sqrt(np.mean(x[int((pause.start + 0.02) * 22050) : int(pause.end * 22050)] ** 2))
    assert quiet < 0.05 * loud


def test_rate_and_errors():
    slow, fast = synthesise("one two three four five", rate=100), synthesise("one two three four five", rate=300)
    assert slow.duration > 1.8 * fast.duration
    for text in ("", "   ", "?!", "..."):
        with pytest.raises(TextError, match="no speakable words"):
            synthesise(text)
    with pytest.raises(VoiceError, match="'xx-nowhere'"):
        synthesise("hello", voice="xx-nowhere")
    with pytest.raises(VoiceError, match="80..450"):
        synthesise("hello", rate=20)


def test_letter_to_sound():
    assert letter_to_sound("42") == ("f", "ao", "r", "t", "iy", "t", "uw")
    assert letter_to_sound("Nguyen")[-2:] == ("eh", "n")


def test_read_audio_any_format_resampled(tmp_path):
    rate = 44100
    t = np.arange(int(0.8 * rate)) / rate
    tone = (0.3 * np.sin(2 * np.pi * 440 * t) * (t > 0.3)).astype(np.float32)
    path = tmp_path / "tone.flac"
    with av.open(str(path), "w") as out:
        stream = out.add_stream("flac", rate=rate, layout="stereo")
        frame = av.AudioFrame.from_ndarray(np.stack([tone, tone], axis=1).reshape(1, -1), format="flt", layout="stereo")
        frame.sample_rate = rate
        for packet in stream.encode(frame):
            out.mux(packet)
        for packet in stream.encode(None):
            out.mux(packet)
    audio = read_audio(path)
    assert audio.rate == ALIGNER_RATE and audio.duration == pytest.approx(0.8, abs=0.01)
    onset, offset = speech_extent(audio.samples, audio.rate)
    assert onset == pytest.approx(0.3, abs=0.011) and offset == pytest.approx(0.8, abs=0.011)


def test_read_audio_errors(tmp_path):
    empty, silent, text = tmp_path / "empty.wav", tmp_path / "silent.wav", tmp_path / "notes.wav"
    with wave.open(str(empty), "wb") as w:
        w.setnchannels(1), w.setsampwidth(2), w.setframerate(16000)
    write_wav(silent, np.zeros(16000, np.int16), 16000)
    text.write_text("not audio at all\n")
    with pytest.raises(AudioError, match="empty"):
        read_audio(empty)
    with pytest.raises(AudioError, match="silent"):
        read_audio(silent)
    with pytest.raises(AudioError, match="cannot read as audio"):
        read_audio(text)
    with pytest.raises(FileNotFoundError):
        read_audio(tmp_path / "missing.wav")


def test_alignment_recovers_the_synthesisers_timings(tmp_path, aligner):
    errors, baseline = [], []
    for text in SENTENCES:
        synthesis, audio = _spoken(tmp_path, text)
        phones = aligner.align(audio, text)
        assert phones[0].start == 0.0 and phones[-1].end == pytest.approx(audio.duration)
        assert len(match_phones(synthesis.phones, phones)) >= 0.9 * sum(p.phone != "sil" for p in synthesis.phones)
        errors += list(boundary_errors(synthesis.phones, phones))
        onset, offset = speech_extent(audio.samples, audio.rate)
        dictionary = [p for w in transcript_words(text) for p in aligner.pronunciation(w)]
        baseline += list(boundary_errors(synthesis.phones, even_spacing(dictionary, onset, offset)))
    assert np.median(errors) <= 0.020 and np.percentile(errors, 90) <= 0.050
    assert np.median(errors) < 0.5 * np.median(baseline)


def test_words_outside_the_dictionary_get_letter_to_sound(tmp_path, aligner):
    _, audio = _spoken(tmp_path, "Mister Zorblaxian counted 42 frobnicated widgets.")
    phones = aligner.align(audio, "Mister Zorblaxian counted 42 frobnicated widgets.")
    assert "zorblaxian" in aligner.added and "42" in aligner.added
    assert sum(p.phone != "sil" for p in phones) > 25


def test_alignment_errors_say_where(tmp_path, aligner):
    _, audio = _spoken(tmp_path, "Every morning I drink a cup of black coffee.")
    long = "Every morning I drink a cup of black coffee " + "and then I walk to the station " * 6
    with pytest.raises(AlignmentError, match=r"word \d+ of \d+"):
        aligner.align(audio, long)
    with pytest.raises(AlignmentError, match="does not account for the speech"):
        aligner.align(audio, "Every morning")
    with pytest.raises(TextError, match="no speakable words"):
        aligner.align(audio, " -- ")
    with pytest.raises(TextError, match=r"^words.txt: transcript: the transcript is empty \(expected the words "
                                        r"spoken in speech.wav\)$"):
        aligner.align(audio, " \n", where="speech.wav", text_where="words.txt")


def test_phone_recognition_without_transcript(tmp_path):
    synthesis, audio = _spoken(tmp_path, SENTENCES[0])
    # A fresh decoder: live cepstral mean normalisation carries over from earlier utterances.
    phones = Aligner().recognise(audio)
    assert phones[0].start == 0.0 and phones[-1].end == pytest.approx(audio.duration)
    spoken = [p for p in phones if p.phone != "sil"]
    truth = sum(p.phone != "sil" for p in synthesis.phones)
    # Less accurate than alignment (synthetic speech is far from the model's training voices),
    # but it finds the speech: phones where the audio is loud, silence where it is not.
    assert 0.4 * truth < len(spoken) < 1.5 * truth
    energy = frame_energy_db(audio.samples, audio.rate)
    loud = energy > energy.max() - 25
    covered = np.zeros(loud.shape, bool)
    for p in spoken:
        covered[int(round(p.start * 100)) : int(round(p.end * 100))] = True
    assert (loud & covered).sum() >= 0.7 * loud.sum()


@pytest.mark.data
def test_recording_follows_the_audio_not_the_phoneme_file(shared_data, aligner):
    path = shared_data / "mpeg4" / "speech" / "demoEnglish.wav"
    text = "Getting married is something you do not want to take lightly."
    audio = read_audio(path)
    phones = aligner.align(audio, text, where=str(path))
    spoken = [p for p in phones if p.phone != "sil"]
    expected = sum(len(aligner.pronunciation(w)) for w in transcript_words(text))
    assert abs(len(spoken) - expected) <= 0.2 * expected
    onset, _ = speech_extent(audio.samples, audio.rate)
    assert abs(spoken[0].start - onset) <= 0.040
    # demoEnglish.txt puts the first phone at 0.22 s; the recording starts later.
    assert spoken[0].start > 0.3


def test_a_long_recording_is_phone_aligned_in_pieces_as_well_as_whole(tmp_path, monkeypatch):
    import speech.align as align

    text = " ".join(SENTENCES * 2)
    synthesis, audio = _spoken(tmp_path, text)
    whole = Aligner().align(audio, text)
    # Pieces of at most 4 s (30 s in use): the phone pass runs on each piece alone.
    monkeypatch.setattr(align, "_PIECE", 4.0)
    aligner = Aligner()
    passes = []
    real_phone_pass = aligner._phone_pass

    def phone_pass(pcm, *args, **kwargs):
        passes.append(len(pcm) / ALIGNER_RATE)
        return real_phone_pass(pcm, *args, **kwargs)

    monkeypatch.setattr(aligner, "_phone_pass", phone_pass)
    pieces = aligner.align(audio, text)
    assert len(passes) >= 3 and max(passes) <= 4.0
    assert [p.phone for p in pieces if p.phone != "sil"] == [p.phone for p in whole if p.phone != "sil"]
    assert pieces[0].start == 0.0 and pieces[-1].end == pytest.approx(audio.duration)
    moved = [abs(a.start - b.start) for a, b in zip([p for p in pieces if p.phone != "sil"],
                                                    [p for p in whole if p.phone != "sil"])]
    assert np.median(moved) == 0.0  # most boundaries exactly where the whole alignment puts them
    # As close to the synthesiser's own timings as the whole alignment is.
    assert len(match_phones(synthesis.phones, pieces)) >= 0.9 * sum(p.phone != "sil" for p in synthesis.phones)
    errors = list(boundary_errors(synthesis.phones, pieces))
    assert np.median(errors) <= 0.020 and np.percentile(errors, 90) <= 0.050


def test_a_truncated_wav_is_named_truncated(tmp_path):
    whole = tmp_path / "whole.wav"
    write_wav(whole, (8000 * np.sin(np.arange(48000) * 0.05)).astype(np.int16), 16000)  # 3 s
    cut = tmp_path / "cut.wav"
    cut.write_bytes(whole.read_bytes()[: 44 + 32000])  # a third of the samples
    with pytest.raises(AudioError) as info:
        read_audio(cut)
    assert str(info.value) == f"{cut}: truncated WAV: its header promises 3.00 s of audio, the file holds 1.00 s"
    assert read_audio(whole).duration == pytest.approx(3.0)


def test_an_unknown_voice_names_close_voices_and_no_program(monkeypatch):
    with pytest.raises(VoiceError) as info:
        synthesise("hello", voice="en-uss")
    message = str(info.value)
    assert message.startswith("voice 'en-uss': eSpeak NG has no such voice; expected a language such as en-us")
    assert "the closest: en-us" in message and "espeak-ng --voices" not in message
    assert synthesise("hello", voice="en-us").duration > 0.2  # the voice is set again for the next call


def test_an_unreadable_audio_input_gives_ffmpegs_words_not_its_errno(tmp_path):
    from render.video import AudioInputError, audio_duration

    garbage = tmp_path / "garbage.wav"
    garbage.write_bytes(b"RIFF" + bytes(range(256)) * 50)
    with pytest.raises(AudioInputError) as info:
        audio_duration(garbage)
    assert str(info.value).startswith(f"{garbage}: cannot open as audio: Invalid data")
    assert "Errno" not in str(info.value)
