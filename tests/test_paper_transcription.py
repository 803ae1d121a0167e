"""paperkit/paper.py against the paper's LaTeX source: every published value and rank.

The source is ``shared/paper/`` beside the repository (as in CI). Without it these tests skip, except
when the environment variable ``CI`` is set: there shared/ is always laid beside the clone, so a
missing source is an error, not a reason to test nothing.
"""

import os
import re
from pathlib import Path

import pytest

from paperkit import paper

TEX = "robotica2008-bayesian-prediction.tex"
COLUMNS = ("pos_if", "head_if", "pos", "head", "tc_if", "tc")
# tests/ -> the repository -> the folder that holds the repository and shared/
SOURCE = Path(__file__).resolve().parents[2] / "shared" / "paper" / TEX


def _tex_path() -> Path | None:
    return SOURCE if SOURCE.exists() else None


def _source_text() -> str:
    p = _tex_path()
    if p is None:
        msg = f"the paper's LaTeX source is not at {SOURCE}"
        if os.environ.get("CI"):
            pytest.fail(msg + " (CI is set: CI lays shared/ beside the clone)")
        pytest.skip(msg)
    return p.read_text(encoding="utf-8", errors="replace")


def parse_tables(text: str) -> dict:
    """{horizon: {label: [(value or None, rank), ...6]}} from the tabulars labelled tab:result1–3."""
    out = {}
    for num, h in ((1, 1), (2, 4), (3, 8)):
        m = re.search(r"\\label\{tab:result%d\}(.*?)\\end\{tabular\}" % num, text, re.S)
        assert m, f"tab:result{num} not found"
        rows = {}
        for line in m.group(1).splitlines():
            cells = [c.strip() for c in line.replace(r"\\", "").split("&")]
            if len(cells) != 7 or cells[0] not in paper.LABELS.values():
                continue
            parsed = []
            for c in cells[1:]:
                c = c.replace(r"\hline", "").strip()
                if c == "---":
                    parsed.append((None, ""))
                    continue
                v = re.fullmatch(r"([0-9.]+)\s*(?:\$\^([abc])\$)?", c)
                assert v, f"cannot read cell {c!r} of table {num}"
                parsed.append((float(v.group(1)), v.group(2) or ""))
            rows[cells[0]] = parsed
        out[h] = rows
    return out


@pytest.fixture(scope="module")
def source():
    return _source_text()


@pytest.fixture(scope="module")
def published(source):
    return parse_tables(source)


def test_every_filter_row_is_in_the_source(published):
    """Each of the three tables has exactly the ten filter rows of paper.py, in the same order."""
    for h, rows in published.items():
        assert list(rows) == [paper.LABELS[n] for n in paper.FILTER_ORDER], h


@pytest.mark.parametrize("h", [1, 4, 8])
def test_values_and_ranks_match_the_source(published, h):
    """Every value and every a/b/c rank of paper.TABLES equals the LaTeX source's."""
    diffs = []
    for n in paper.FILTER_ORDER:
        for col, (v, r) in zip(COLUMNS, published[h][paper.LABELS[n]]):
            cell = paper.TABLES[h][n][col]
            if cell.value != v or cell.rank != r:
                diffs.append((n, col, (cell.value, cell.rank), (v, r)))
    assert not diffs


def test_parser_reads_a_known_cell(published):
    """The parser itself: table 2, SPPF, position w/IF is 0.0192 with rank a (the text's 'slightly better')."""
    assert published[4]["SPPF"][0] == (0.0192, "a")
    assert published[1]["PF"][0] == (None, "")


# ---- the numbers of the text: paper.TEXT_VALUES ---------------------------------------------------
_WORDS = {"five": 5}


def _sections(text: str) -> dict:
    """{number: whitespace-normalized text} of the numbered \\section{...} of the LaTeX source."""
    heads = list(re.finditer(r"\\section(\*?)\{", text))
    out, k = {}, 0
    for i, m in enumerate(heads):
        if m.group(1):
            continue
        k += 1
        end = heads[i + 1].start() if i + 1 < len(heads) else len(text)
        out[k] = " ".join(text[m.start():end].split())
    return out


def test_sections_are_the_papers(source):
    """The section splitter finds §5 'Experimental Results' and §6 'Conclusions and Future Work'."""
    sec = _sections(source)
    assert sec[5].startswith(r"\section{Experimental Results}")
    assert sec[6].startswith(r"\section{Conclusions and Future Work}")


@pytest.mark.parametrize("key", sorted(paper.TEXT_VALUES))
def test_text_value_is_in_its_section(source, key):
    """Each paper.TEXT_VALUES entry: its quote stands in the LaTeX source in the section it names, and
    the number stands in the quote as printed (a numeral, not part of a longer one, or a word)."""
    tv = paper.TEXT_VALUES[key]
    assert tv.quote in _sections(source)[tv.section], (key, tv.section)
    printed = tv.printed or f"{tv.value:g}"
    assert re.search(r"(?<![\d.])" + re.escape(printed) + r"(?!\d|\.\d)", tv.quote), (key, printed)
    assert _WORDS.get(printed, None) == tv.value if printed.isalpha() else float(printed) == tv.value


def _published_numbers() -> set:
    """The published numbers that code must read from paper.py rather than type: every non-integer
    table value and text value, and the text's integers from 100 up (particles, points)."""
    vals = {tv.value for tv in paper.TEXT_VALUES.values()}
    vals |= {c.value for t in paper.TABLES.values() for row in t.values() for c in row.values()
             if c.value is not None}
    return {float(v) for v in vals if v != int(v) or v >= 100}


def test_claims_type_no_published_number():
    """paperkit/claims.py (code, strings, comments, docstrings) holds no published number as a literal:
    its checks and 'paper says' texts read them from paper.TABLES and paper.TEXT_VALUES."""
    import io
    import tokenize

    import paperkit.claims as claims_module
    published = _published_numbers()
    src = Path(claims_module.__file__).read_text(encoding="utf-8")
    found = []
    for tok in tokenize.generate_tokens(io.StringIO(src).readline):
        if tok.type == tokenize.NUMBER:
            cands = [tok.string]
        elif tok.type in (tokenize.STRING, tokenize.COMMENT):
            cands = re.findall(r"(?<![\w.])\d+(?:\.\d+)?(?![\w.])", tok.string)
        else:
            continue
        for c in cands:
            try:
                v = float(c)
            except ValueError:
                continue
            if v in published:
                found.append((tok.start[0], c))
    assert not found, f"published numbers typed in claims.py (line, literal): {found}"
