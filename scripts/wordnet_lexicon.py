#!/usr/bin/env python3
"""Builds the preference parser's WordNet lexicon (lang/lexicon_wordnet.inc) from Debian's
WordNet 3.0 database (wordnet-base: /usr/share/wordnet), so that words the hand table never
listed still steer the policy ("gingerly", "leisurely", "pronto", "hastily"...).

From the senses of MO-VLA's five words (SEEDS below) it follows, within adjectives and adverbs:
synonyms (the synset's other lemmas), pertainyms (an adverb's adjective, and the adverbs of an
adjective), similar-to (adjective clusters) and antonyms. An antonym mirrors the polarity as the
parser's negation does (e' = 0.5 - 0.5 (e - 0.5): the opposite of "rapidly" is "carefully").
Each word keeps the efficiency of its nearest path to a seed; a word reached with two
directions is dropped as ambiguous. REVIEWED_OUT lists the words read and refused (senses that
drift, words a task instruction uses). The output is a C++ initialiser list, one entry a line:
  {"gingerly", "carefully"},  // similar-to of careful (carefully)

    python3 scripts/wordnet_lexicon.py > lang/lexicon_wordnet.inc      # regenerate
    python3 scripts/wordnet_lexicon.py --check lang/lexicon_wordnet.inc  # the build's check

--check exits 0 when the file is what WordNet gives, 1 with a diff when not, 77 (skip) without
the database.
"""
import argparse
import difflib
import os
import sys

WN = os.environ.get("WNHOME", "/usr/share/wordnet")
CANON = {"rapidly": 0.9, "swiftly": 0.7, "balanced": 0.5, "carefully": 0.3, "precisely": 0.1}
# (lemma, part of speech, sense numbers to start from (1-based, as WordNet's index lists them),
# the canonical word it stands for, how many relations to follow from it). The five words go
# four steps; a few words of the parser's hand table that WordNet files far from them
# ("leisurely" is more than four antonym and similar-to steps from "rapidly") go two.
SEEDS = [("rapidly", "r", [1], "rapidly", 4), ("swiftly", "r", [1], "swiftly", 4),
         ("carefully", "r", [1, 2], "carefully", 4), ("precisely", "r", [1, 2], "precisely", 4),
         ("balanced", "a", [1], "balanced", 4),
         ("hastily", "r", [1], "rapidly", 2), ("hurriedly", "r", [1], "rapidly", 2),
         ("promptly", "r", [2], "swiftly", 2), ("gently", "r", [1, 2, 3], "carefully", 2),
         ("slowly", "r", [1], "carefully", 2)]
# Read and refused: senses that drift from speed or care, and words task instructions use.
REVIEWED_OUT = {
    "just", "on the button", "on the dot", "on the nose", "incisively", "apace",  # "precisely" senses off the point
    "exact", "right", "correct", "accurate",  # adjectives of exactness reached from "precisely": kept by the hand table
    "unbalanced", "imbalanced", "balanced", "poised", "counterbalanced", "harmonious", "proportionate", "symmetrical",
    "well-balanced", "equilibrate", "equilibrated", "labile", "stable", "unstable", "isotonic", "tasteful",
    "fast", "quick", "rapid", "swift",  # the hand table has these
    "hot", "flying", "high-speed", "high-velocity", "fast-paced", "meteoric", "smart", "express", "instantaneous",
    "immediate", "instant", "winged", "windy", "blistering", "double-quick", "expeditious",
    "jiffy", "quick-witted", "ready", "alert", "agile", "nimble", "spry", "lissome",
    "lithe", "supple", "light", "light-footed", "lightsome", "tripping", "prompt", "fleet", "speedy", "rushing",
    "blue", "brisk", "bright", "warm", "sharp", "cold", "close",
    # read from the depth-3 list and refused: senses of exactness, size, truth or shape, not of speed or care
    "certain", "sure", "dead", "direct", "fine", "nice", "very", "narrow", "minute", "particular", "perfect",
    "literal", "mathematical", "photographic", "microscopic", "microscopically", "skillful", "straight", "general",
    "free", "liberal", "odd", "round", "rough", "loose", "passing", "wrong", "incorrect", "casual", "brainish",
    "approximate", "approximative", "bumper-to-bumper", "long-play", "long-playing", "sulky", "lazy", "tight",
    "religiously", "closely", "drawn-out", "detailed", "elaborate", "elaborated", "blow-by-blow", "verbatim",
    "word-perfect", "letter-perfect", "finespun", "hairsplitting", "protective", "fabian", "studious", "studiously",
    "pokey", "poky", "easy", "counterpoised", "self-balancing", "proportionately", "disproportionately",
    "restrained", "laggard", "dilatory", "strict",
    "as a formality", "pro forma", "disproportional", "disproportionate", "erroneous", "fallacious", "false",
    "falsely", "incorrectly", "liberally", "mistaken", "religious",
    "intense", "moderate", "temperate", "mild-mannered", "discreet", "readily",
}


def records(kind, pos):
    """The lines of WordNet's KIND.adj or KIND.adv (kind "data" or "index"), licence header skipped."""
    with open(os.path.join(WN, kind + "." + {"a": "adj", "r": "adv", "v": "verb", "n": "noun"}[pos]), encoding="latin-1") as f:
        for line in f:
            if not line.startswith("  "):
                yield line


def load(pos):
    """{offset: (lemmas, pointers, gloss)} of data.<pos>; pointers (symbol, offset, pos, source/target)."""
    out = {}
    for line in records("data", pos):
        head, _, gloss = line.partition(" | ")
        t = head.split()
        off, n = t[0], int(t[3], 16)
        lemmas = [t[4 + 2 * i] for i in range(n)]
        i = 4 + 2 * n
        np_ = int(t[i])
        ptrs = [(t[i + 1 + 4 * k], t[i + 2 + 4 * k], t[i + 3 + 4 * k], t[i + 4 + 4 * k]) for k in range(np_)]
        out[off] = ([clean(l) for l in lemmas], ptrs, gloss.strip())
    return out


def clean(lemma):
    """WordNet's lemma as the parser reads words: lower case, spaces, no (a)/(p) markers."""
    if "(" in lemma:
        lemma = lemma[:lemma.index("(")]
    return lemma.replace("_", " ").lower()


def index(pos):
    """{lemma: [synset offsets in sense order]} of index.<pos>."""
    out = {}
    for line in records("index", pos):
        t = line.split()
        n_syn, n_ptr = int(t[2]), int(t[3])
        out[t[0]] = t[6 + n_ptr:6 + n_ptr + n_syn]
    return out


def ly_forms(adj):
    """The adverbs English's -ly rules make of an adjective (WordNet's index spells them with _)."""
    if " " in adj or "-" in adj:
        return []
    out = [adj + "ly"]
    if adj.endswith("y"):
        out.append(adj[:-1] + "ily")
    if adj.endswith("le"):
        out.append(adj[:-1] + "y")
    if adj.endswith("ic"):
        out.append(adj + "ally")
    return out


# Gloss words that carry a direction, for the gloss pass below (beside every word the relation
# pass found): "forthwith" is glossed "without delay or hesitation", "dawdle" "take one's time;
# proceed slowly".
GLOSS_ANCHORS = {
    "fast": "rapidly", "quickly": "rapidly", "quick": "rapidly", "rapid": "rapidly", "rapidly": "rapidly",
    "speed": "rapidly", "speedily": "rapidly", "haste": "rapidly", "hastily": "rapidly", "hurry": "rapidly",
    "hurriedly": "rapidly", "swift": "swiftly", "swiftly": "swiftly", "promptly": "swiftly", "prompt": "swiftly",
    "slowly": "carefully", "slow": "carefully", "leisurely": "carefully", "unhurried": "carefully",
    "careful": "carefully", "carefully": "carefully", "caution": "carefully",
    "cautious": "carefully", "cautiously": "carefully", "gently": "carefully", "gentle": "carefully",
    "gradually": "carefully", "delay": "carefully", "hesitation": "carefully", "precise": "precisely",
    "precisely": "precisely", "accurately": "precisely", "exactly": "precisely", "meticulous": "precisely",
}
GLOSS_MOTION = {"move", "moving", "proceed", "go", "advance", "act", "travel", "run", "walk", "work", "do"}
GLOSS_NEGATORS = {"without", "no", "not", "lacking", "lack", "never", "least"}
# An adjective's definition must say how something is done or moves, or start with the anchor.
GLOSS_MANNER = {"moving", "done", "performed", "acting", "marked", "characterized", "showing", "manner", "way",
                "pace", "tempo", "speed"}
# Dispositions, not paces ("quick to take offense", "slow to learn", "free of worry and care").
GLOSS_NOT_PACE = [("quick", "to"), ("slow", "to"), ("free", "of"), ("quickly", "aroused")]
# Words of task instructions and everyday verbs with many senses: never read from a gloss.
GLOSS_STOP = {"run", "running", "go", "move", "get", "take", "make", "put", "turn", "press", "open", "close",
              "push", "pull", "drive", "place", "lift", "hold", "set", "leave", "keep", "work", "act", "do",
              "come", "stay", "stop", "start", "plate", "block", "button", "door", "drawer", "window", "nail"}


def gloss_words(gloss):
    """The words of a gloss's definitions: the text before its first quoted example."""
    text = gloss.split('"')[0].replace(";", " ; ").replace(",", " ").replace("(", " ").replace(")", " ")
    return [w.strip(".'").lower() for w in text.split() if w.strip(".'")]


def gloss_direction(words, known):
    """The efficiency a gloss's words point to (a negator earlier in the same definition mirrors
    it), or None when they point both ways or nowhere."""
    es = []
    negated = False
    for w in words:
        if w == ";":
            negated = False
        elif w in GLOSS_NEGATORS:
            negated = True
        elif w in known:
            es.append(mirror(known[w]) if negated else known[w])
    if not es or (min(es) < 0.5 < max(es)) or any(e == 0.5 for e in es):
        return None
    return sum(es) / len(es)


def ing_forms(verb):
    if " " in verb or "-" in verb:
        return []
    return [verb[:-1] + "ing"] if verb.endswith("e") and not verb.endswith("ee") else [verb + "ing"]


def mirror(e):
    return 0.5 - 0.5 * (e - 0.5)


def nearest(e):
    return min(CANON, key=lambda c: (abs(CANON[c] - e), -CANON[c] if e >= 0.5 else CANON[c]))


def build():
    data = {"a": load("a"), "r": load("r")}
    idx = {"a": index("a"), "r": index("r")}
    # adverbs of each adjective synset (the reverse of the adverbs' pertainym pointers)
    adverbs_of = {}
    for off, (_, ptrs, _) in data["r"].items():
        for sym, o, p, _ in ptrs:
            if sym == "\\" and p in ("a", "s"):
                adverbs_of.setdefault(o, set()).add(off)
    best = {}  # word -> (depth, efficiency, why)
    frontier = []
    for lemma, pos, senses, canon, reach in SEEDS:
        for s in senses:
            frontier.append((pos, idx[pos][lemma][s - 1], CANON[canon], 0, lemma, reach))
    seen = set()
    while frontier:
        pos, off, e, depth, why, reach = frontier.pop(0)
        if (pos, off, e) in seen or depth > reach:
            continue
        seen.add((pos, off, e))
        lemmas, ptrs, _ = data[pos][off]
        for w in lemmas:
            prev = best.get(w)
            if prev is None or depth < prev[0]:
                best[w] = (depth, e, why)
            elif depth == prev[0] and prev[1] is not None and nearest(prev[1]) != nearest(e):
                best[w] = (depth, None, why)  # two directions at one distance: ambiguous
        nxt = []
        for sym, o, p, _ in ptrs:
            p = "a" if p == "s" else p
            if p not in data:
                continue
            if sym in ("\\", "&"):
                nxt.append((p, o, e, sym))
            elif sym == "!":
                nxt.append((p, o, mirror(e), sym))
        if pos == "a":
            nxt += [("r", o, e, "adverb") for o in adverbs_of.get(off, ())]
        rel = {"\\": "pertainym", "&": "similar-to", "!": "antonym", "adverb": "adverb"}
        for p, o, e2, sym in nxt:
            frontier.append((p, o, e2, depth + 1, f"{rel[sym]} of {lemmas[0]} ({why})", reach))
    # An adjective's adverb that WordNet lists but files under another sense ("gradual" ->
    # "gradually"): English's -ly rules, kept only where index.adv has the result.
    for w, (depth, e, why) in list(best.items()):
        if e is None or w in REVIEWED_OUT:
            continue
        for adv in ly_forms(w):
            if adv in idx["r"] and adv not in best:
                best[adv] = (depth + 1, e, f"-ly adverb of {w} ({why})")
    # The gloss pass: an adverb, adjective or verb that no relation reaches is read through the
    # definition of its first sense, whose words must include GLOSS_ANCHORS of one direction (a
    # negator up to two words back mirrors one). The definition must be short (at most 8 words)
    # and say a pace, not a disposition; a verb's must name a motion and an adjective's a manner;
    # and the lemma may have at most 4 senses over all parts of speech, so that common words
    # ("heavy", "course", "due") keep their everyday meaning.
    data["v"] = load("v")
    idx["v"] = index("v")
    idx["n"] = index("n")
    known = {w: CANON[c] for w, c in GLOSS_ANCHORS.items()}
    senses_of = {}  # every part of speech's senses of a lemma, nouns included
    for pos in ("n", "v", "a", "r"):
        for lemma, offs in idx[pos].items():
            senses_of[lemma] = senses_of.get(lemma, 0) + len(offs)
    for pos in ("r", "a", "v"):
        for lemma, senses in idx[pos].items():
            w = clean(lemma)
            if (w in best and best[w][1] is not None) or w in known or w in REVIEWED_OUT or w in GLOSS_STOP or senses_of[lemma] > 4:
                continue
            gloss = data[pos][senses[0]][2]
            words = gloss_words(gloss)
            pairs = list(zip(words, words[1:]))
            if len([x for x in words if x != ";"]) > 8 or any(p in pairs for p in GLOSS_NOT_PACE):
                continue
            if pos == "v" and not any(m in words for m in GLOSS_MOTION):
                continue
            if pos == "a" and not (words[0] in known or any(m in words for m in GLOSS_MANNER)):
                continue
            use = known if pos == "r" else {k: v for k, v in known.items() if k != "gradually"}
            e = gloss_direction(words, use)
            if e is None:
                continue
            why = f"gloss of {w} ({pos}): {gloss.split(chr(34))[0].strip(' ;')}"
            best[w] = (9, e, why)
            if pos == "v":
                for f in ing_forms(w):
                    if f not in best and f not in known and f not in GLOSS_STOP:
                        best[f] = (9, e, f"-ing form of {w}, {why}")
    rows = []
    for w, (depth, e, why) in sorted(best.items()):
        if e is None or w in REVIEWED_OUT or w in CANON or not all(c.isalpha() or c in " -'" for c in w):
            continue
        rows.append(f'{{"{w}", "{nearest(e)}"}},  // {why if depth else "synonym of " + why}')
    return "// Generated by scripts/wordnet_lexicon.py from WordNet 3.0 (wordnet-base); do not edit.\n" + \
           "// The build's lexicon_wordnet test checks it against the database.\n" + "\n".join(rows) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", metavar="FILE", help="compare FILE with what WordNet gives")
    a = ap.parse_args()
    if not os.path.exists(os.path.join(WN, "data.adv")):
        print(f"SKIP: no WordNet database at {WN} (apt-get install wordnet-base)")
        sys.exit(77 if a.check else 1)
    text = build()
    if not a.check:
        sys.stdout.write(text)
        return
    have = open(a.check).read()
    if have != text:
        sys.stdout.writelines(difflib.unified_diff(have.splitlines(True), text.splitlines(True), a.check, "WordNet"))
        print(f"{a.check} differs from what WordNet gives: regenerate it with scripts/wordnet_lexicon.py")
        sys.exit(1)
    print(f"{a.check}: {text.count(chr(10)) - 2} entries, as WordNet gives")


if __name__ == "__main__":
    main()
