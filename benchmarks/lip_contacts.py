"""Lips that close: the bilabial inner-lip gap with the contacts against the plain blend.

For each utterance, the timed phones become a track the way ``say`` and ``play --phonemes`` make
it (:func:`runtime.lipsync.phonemes.segments_track`, 200 samples/s so a midpoint is not rounded to a
frame), once with the lip contacts (:mod:`runtime.lipsync.contacts`: the package's mouth feature points
given) and once as the plain dominance blend a user without them gets (no feature points). At
each phone's midpoint the inner-lip gap is the 3-D distance between FDP 2.2 and 2.3 on the
phantom; the bilabial criterion is the largest gap at a /p b m/ over the median gap at the
vowels (want <= 30 %). Beside it: the worst vertical gap at a bilabial (mm) and the largest
distance of the lower lip from its labiodental target at /f v/ (mm).

Utterances: the MPEG-4 phoneme file ``demoEnglish.txt`` (when ``../shared/data`` is there) and
the speech benchmarks' sentences as eSpeak NG says them.

Usage::

    python benchmarks/lip_contacts.py            # phantom seed 0
    python benchmarks/lip_contacts.py --seed 3
    python benchmarks/lip_contacts.py --package facecap.cpkg   # a built speaker (needs FDP 2.2/2.3)
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from conformation.phantom.fdp import with_mpeg4
from conformation.phantom.head import phantom_package
from runtime.lipsync.contacts import CONTACTS
from runtime.lipsync.phonemes import phone_segments, read_phonemes, segments_track
from speech.espeak import synthesise

from _common import DATA, SENTENCES, machine_line

VOWELS = {"open", "mid", "spread", "rounded", "round_close", "open_round", "schwa"}


def lips(package, alpha):
    """(N, 3) from FDP 2.3 to FDP 2.2 (inner lower to inner upper lip midpoint) at (N, P) alpha, mm."""
    index = [package.fdp["2.2"], package.fdp["2.3"]]
    points = package.mean[index][None] + np.einsum("nk,kvc->nvc", alpha, package.basis[:, index])
    return points[:, 0] - points[:, 1]


def measure(segments, package, *, contacts):
    """The bilabial ratio, worst vertical bilabial gap and labiodental miss of one utterance."""
    track = segments_track(segments, fps=200, package=package if contacts else None,
                           names=package.parameter_names)
    mids = np.array([(s.start + s.end) / 2 for s in segments])
    alpha = np.stack([np.interp(mids, track.times, track.values[:, k]) for k in range(len(package.parameters))],
                     axis=1)
    vector = lips(package, alpha)
    gap = np.linalg.norm(vector, axis=1)
    kind = np.array([s.viseme for s in segments])
    bilabial, vowel, labiodental = kind == "bilabial", np.isin(kind, list(VOWELS)), kind == "labiodental"
    result = {"bilabials": int(bilabial.sum())}
    if bilabial.any():
        result["ratio"] = float(gap[bilabial].max() / np.median(gap[vowel]))
        result["vertical_mm"] = float(np.abs(vector[bilabial, 1]).max())
    if labiodental.any():
        target = np.zeros(3)
        for _, _, axis, value in CONTACTS["labiodental"]:
            target[axis] = value
        result["labiodental_miss_mm"] = float(np.linalg.norm(vector[labiodental][:, 1:] - target[1:], axis=1).max())
    return result


def utterances():
    """(name, segments) of every utterance measured."""
    found = []
    demo = DATA / "mpeg4" / "speech" / "demoEnglish.txt"
    if demo.is_file():
        found.append(("demoEnglish.txt", read_phonemes(demo)))
    for text in SENTENCES:
        found.append((text, phone_segments(synthesise(text).phones)))
    return found


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0, help="phantom anatomy seed")
    parser.add_argument("--package", help="a package with FDP 2.2 and 2.3 instead of the phantom")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = parser.parse_args()
    if args.package:
        from runtime.package import load_package

        package = load_package(args.package)
    else:
        package = with_mpeg4(phantom_package(args.seed, texture_size=64))
    rows = [(name, measure(segments, package, contacts=True), measure(segments, package, contacts=False))
            for name, segments in utterances()]
    if args.json:
        print(json.dumps([{"utterance": n, "contacts": c, "blend": b} for n, c, b in rows], indent=1))
        return
    print(machine_line())
    print(f"{args.package or f'phantom seed {args.seed}'}; FDP 2.2-2.3 gap at phone midpoints; want bilabial/vowel <= 30 %")
    print(f"{'utterance':52s} {'contacts':>9s} {'blend':>7s} {'vert mm':>8s} {'f/v miss mm':>11s}")
    ratios = []
    for name, with_contacts, blend in rows:
        if "ratio" not in with_contacts:
            continue
        ratios.append((with_contacts["ratio"], blend["ratio"]))
        miss = with_contacts.get("labiodental_miss_mm")
        print(f"{name[:52]:52s} {100 * with_contacts['ratio']:8.1f}% {100 * blend['ratio']:6.1f}% "
              f"{with_contacts['vertical_mm']:8.2f} {'' if miss is None else f'{miss:11.2f}'}")
    ours, plain = np.array(ratios).T
    print(f"{'median / worst':52s} {100 * np.median(ours):5.1f}/{100 * ours.max():.1f}% "
          f"{100 * np.median(plain):4.1f}/{100 * plain.max():.1f}%; utterances within 30 %: "
          f"{int((ours <= 0.30).sum())} of {len(ours)} (blend {int((plain <= 0.30).sum())})")


if __name__ == "__main__":
    main()
