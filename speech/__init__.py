"""Speech for the talking head: text to speech with its phone timings, and recordings aligned to
their words.

- :mod:`speech.espeak`: eSpeak NG synthesis with the synthesiser's own phoneme timings, and its
  letter-to-sound rules.
- :mod:`speech.align`: PocketSphinx forced alignment of a transcript to audio at phone level,
  and phone recognition when there is no transcript.
- :mod:`speech.audio`: any audio FFmpeg reads (PyAV), resampled, checked for speech.
- :mod:`speech.phoneset`: eSpeak NG's IPA to the ARPAbet phones of the CMU dictionary.

Timed phones go to articulation tracks through :mod:`runtime.lipsync.phonemes`. This package imports
``runtime`` only (never ``render`` or ``conformation``); the command line composes it.
"""
