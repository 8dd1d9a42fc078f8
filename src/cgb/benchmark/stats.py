"""Statistics of a built benchmark: description and sample counts, word frequencies.

Reads ``descriptions.csv`` and ``samples.jsonl`` of a benchmark root and
counts them by relation, coarse type, target category, unique / multiple and
changed / static target and anchor; ``plot_word_frequency`` draws the most
frequent utterance words (the paper shows a word cloud; a bar chart says the
same with exact counts).
"""

from __future__ import annotations

import io
import re
from collections import Counter
from pathlib import Path

from cgb.benchmark.descriptions import Description, read_descriptions_csv
from cgb.benchmark.record import COARSE_TYPE, RELATIONS
from cgb.benchmark.samples import read_samples, sample_mix
from cgb.scenes.errors import atomic_write

#: Words left out of the word frequencies (articles and template glue).
STOP_WORDS = frozenset({
    "the", "a", "an", "that", "is", "are", "which", "find", "locate", "choose", "select", "pick", "and",
    "to", "from", "of", "it", "its", "them", "their", "with",
})

WORD_FIGURE = "word_frequency.png"


def _changed(status: str) -> bool:
    return status != "static"


def _ordered(counter: Counter, order: tuple[str, ...] | None = None) -> dict[str, int]:
    if order is not None:
        return {k: counter[k] for k in order if counter[k]}
    return dict(sorted(counter.items(), key=lambda kv: (-kv[1], kv[0])))


def description_stats(descs: list[Description]) -> dict:
    """Counts of descriptions by relation, type, category, instance and change status."""
    coarse_order = tuple(dict.fromkeys(COARSE_TYPE[r] for r in RELATIONS))
    return {
        "total": len(descs),
        "scans": len({d.scan_id for d in descs}),
        "scenes": len({d.scene_id for d in descs}),
        "relation": _ordered(Counter(d.relation for d in descs), RELATIONS),
        "coarse_type": _ordered(Counter(d.coarse_type for d in descs), coarse_order),
        "category": _ordered(Counter(d.target_label for d in descs)),
        "anchor_category": _ordered(Counter(a for d in descs for a in d.anchor_labels)),
        "instance": _ordered(Counter("multiple" if d.distractor_ids else "unique" for d in descs)),
        "target": _ordered(Counter("changed" if _changed(d.target_status) else "static" for d in descs)),
        "anchor": _ordered(Counter("changed" if any(map(_changed, d.anchor_status)) else "static"
                                   for d in descs)),
    }


def word_frequencies(utterances: list[str], stop_words: frozenset[str] = STOP_WORDS) -> Counter:
    """Word counts over utterances (lower case, letters only, stop words left out)."""
    c: Counter = Counter()
    for u in utterances:
        c.update(w for w in re.findall(r"[a-z]+", u.lower()) if w not in stop_words)
    return c


def plot_word_frequency(freq: Counter, path: str | Path, *, top: int = 30, title: str = "") -> Path:
    """Horizontal bar chart of the ``top`` most frequent words, saved as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    items = freq.most_common(top)
    fig, ax = plt.subplots(figsize=(7, max(2.5, 0.28 * len(items) + 1)))
    if items:
        words, counts = zip(*items, strict=True)
        ax.barh(range(len(words)), counts, color="#3b6ea5")
        ax.set_yticks(range(len(words)), labels=words)
        ax.invert_yaxis()
    ax.set_xlabel("occurrences")
    ax.set_title(title or f"Top {len(items)} words of the utterances")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write(path, buf.getvalue())
    return path


def benchmark_stats(root: str | Path, *, figure: bool = True, top_words: int = 30) -> dict:
    """All statistics of a benchmark root; writes ``word_frequency.png`` into it with ``figure``."""
    root = Path(root)
    dpath, spath = root / "descriptions.csv", root / "samples.jsonl"
    if not dpath.is_file():
        raise FileNotFoundError(f"{dpath}: missing (not a benchmark root? run `cgb build` first)")
    descs = read_descriptions_csv(dpath)
    samples = read_samples(spath) if spath.is_file() else []
    freq = word_frequencies([d.utterance for d in descs])
    out = {
        "root": str(root),
        "descriptions": description_stats(descs),
        "samples": {"total": len(samples), **sample_mix(samples),
                    "coarse_type": _ordered(Counter(s.coarse_type for s in samples)),
                    "category": _ordered(Counter(s.target_label for s in samples))},
        "words": dict(freq.most_common(top_words)),
    }
    if figure:
        out["word_figure"] = str(plot_word_frequency(freq, root / WORD_FIGURE, top=top_words))
    return out
