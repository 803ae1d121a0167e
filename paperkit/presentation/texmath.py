"""Inline math for the report pages: LaTeX to self-contained SVG with matplotlib's mathtext.

Text, captions and table cells mark math as ``$…$`` (as Markdown and Jupyter do). The HTML page
renders each piece with :class:`MathRenderer` into an inline ``<svg>`` whose glyphs are ``<use>``
references to one shared ``<defs>`` block (:meth:`MathRenderer.defs`), so the page stays offline
and small; the Markdown page leaves the TeX to the repository host (``$`…`$``).

mathtext has no ``matrix`` environment: ``\\left[\\begin{matrix} a & b \\\\ c & d \\end{matrix}\\right]``
is laid out here (cells centred in their columns, the block centred on the math axis, the
delimiters drawn as strokes). A few commands mathtext lacks are rewritten (:func:`normalize`);
anything it still cannot parse falls back to a Unicode approximation, recorded in
:attr:`MathRenderer.failures` so that a test can insist on none.

:func:`split_math` finds ``$…$`` in a text; :func:`delimit_math` puts ``$…$`` around the TeX that a
text carries without delimiters (the errata's consequences: ``P_1^T P_1 = \\left[…\\right]``, ``A_22``,
``H^{-1}``), leaving words with underscores (equation labels such as ``dyn_lcs``) alone.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass, field

__all__ = ["MathRenderer", "split_math", "delimit_math", "mark_math", "normalize", "unicode_fallback", "MATH_RE"]

#: ``$…$``: no space just inside the dollars, no digit just after the closing one (pandoc's rule)
MATH_RE = re.compile(r"(?<![\\$])\$(?=[^\s$])((?:\\\$|[^$])*?[^\s\\$])\$(?!\d)")

_SCALE = 100.0          # mathtext units per em (a 100 pt font at 72 dpi)
_AXIS = 25.0            # height of the math axis above the baseline (the minus sign), units
_GAP = 12.0             # between pieces of one expression (text, matrix, text)


def split_math(text: str) -> list[tuple[bool, str]]:
    """[(is_math, piece), …] of ``text``, the math pieces without their dollars."""
    out, pos = [], 0
    for m in MATH_RE.finditer(text):
        if m.start() > pos:
            out.append((False, text[pos:m.start()]))
        out.append((True, m.group(1)))
        pos = m.end()
    if pos < len(text):
        out.append((False, text[pos:]))
    return out


def normalize(tex: str) -> str:
    """Rewrite what mathtext does not read: ``\\mathbf z`` → ``\\mathbf{z}``, ``\\tfrac`` → ``\\frac``,
    ``A_22`` → ``A_{22}``, ``\\boldsymbol`` → ``\\mathbf``, ``\\|`` delimiters, ``\\!``."""
    s = tex.replace(r"\boldsymbol", r"\mathbf").replace(r"\tfrac", r"\frac").replace(r"\dfrac", r"\frac")
    s = re.sub(r"\\(mathbf|mathbb|mathrm|mathit|mathcal|mathsf)\s+(\\[A-Za-z]+|[A-Za-z0-9])", r"\\\1{\2}", s)
    s = re.sub(r"([_^])(\d{2,})", r"\1{\2}", s)
    s = s.replace(r"\!", "")
    return s


# ---- Unicode fallback (only when mathtext cannot parse a piece) ------------------------------
_UNICODE = {r"\alpha": "α", r"\beta": "β", r"\gamma": "γ", r"\delta": "δ", r"\epsilon": "ε", r"\theta": "θ",
            r"\kappa": "κ", r"\lambda": "λ", r"\mu": "μ", r"\nu": "ν", r"\pi": "π", r"\rho": "ρ", r"\sigma": "σ",
            r"\tau": "τ", r"\phi": "φ", r"\chi": "χ", r"\psi": "ψ", r"\omega": "ω", r"\Delta": "Δ", r"\Sigma": "Σ",
            r"\times": "×", r"\cdot": "·", r"\in": "∈", r"\partial": "∂", r"\infty": "∞", r"\le": "≤",
            r"\ge": "≥", r"\approx": "≈", r"\sim": "~", r"\pm": "±", r"\ne": "≠", r"\to": "→"}


def unicode_fallback(tex: str) -> str:
    """A rough Unicode reading of ``tex`` (Greek letters and operators, no commands or braces)."""
    s = re.sub(r"\\begin\{\w*matrix\}|\\end\{\w*matrix\}", "", tex)
    s = s.replace(r"\\", "; ").replace("&", ", ")
    s = re.sub(r"\\frac\{([^{}]*)\}\{([^{}]*)\}", r"(\1)/(\2)", s)
    for k in sorted(_UNICODE, key=len, reverse=True):
        s = re.sub(re.escape(k) + r"(?![A-Za-z])", _UNICODE[k], s)
    s = re.sub(r"\\(left|right)\s*\\?", "", s)
    s = re.sub(r"\\[A-Za-z]+\s*", "", s)
    s = s.replace("\\", "").replace("{", "").replace("}", "")
    return re.sub(r"\s+", " ", s).strip()


# ---- auto-delimiting TeX inside plain text ----------------------------------------------------
_SUB = r"(?:\{[^{}]*\}|[−\-]?[A-Za-z0-9]{1,3}(?![A-Za-z0-9]))"
_TOKEN = re.compile(r"(?<![A-Za-z\\])(?:\\[A-Za-z]+(?:\s*\{[^{}]*\})*|[A-Za-zα-ωΑ-Ω](?=[_^]))(?:[_^]" + _SUB + r")*")
_JOIN = re.compile(r"^\s*[=+×·]?\s*$")


def _balanced_left_right(text: str, start: int) -> int:
    """End index of the ``\\left … \\right<delim>`` group that starts at ``start``."""
    depth, i = 0, start
    pat = re.compile(r"\\left|\\right")
    while True:
        m = pat.search(text, i)
        if m is None:
            return len(text)
        depth += 1 if m.group() == r"\left" else -1
        i = m.end()
        if depth == 0:
            d = re.match(r"\s*(\\\||\\\}|[\]\)|.}])", text[i:])
            return i + (d.end() if d else 0)


def delimit_math(text: str) -> str:
    """``text`` with ``$…$`` around the TeX it carries undelimited; text already holding ``$`` is returned as is."""
    if "$" in text:
        return text
    spans, i = [], 0
    while i < len(text):
        if text.startswith(r"\left", i):
            j = _balanced_left_right(text, i)
            spans.append([i, j])
            i = j
            continue
        m = _TOKEN.match(text, i)
        if m and m.end() > i and (m.group().startswith("\\") or re.search(r"[_^]", m.group())):
            spans.append([i, m.end()])
            i = m.end()
            continue
        i += 1
    merged = []
    for a, b in spans:
        if merged and _JOIN.match(text[merged[-1][1]:a]):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    out, pos = [], 0
    for a, b in merged:
        out += [text[pos:a], "$", text[a:b], "$"]
        pos = b
    out.append(text[pos:])
    return "".join(out)


def mark_math(s: str) -> str:
    """``$s$`` when ``s`` is TeX as a whole (``P_0``, ``B_2\\ \\text{prefactor}``, ``a_1, a_2``), plain text
    left as it is (``discretization``), and :func:`delimit_math` for a mixture (``B_2, row 2``)."""
    if "$" in s or not re.search(r"[\\^_]", s):
        return s
    words = re.sub(r"\\text\{[^{}]*\}|\\[A-Za-z]+", " ", s)
    return delimit_math(s) if re.search(r"[A-Za-z]{3,}", words) else f"${s}$"


# ---- layout --------------------------------------------------------------------------------------
@dataclass
class _Box:
    """A laid-out piece: origin at the left end of the baseline, y up, mathtext units."""
    width: float = 0.0
    ascent: float = 0.0
    descent: float = 0.0
    uses: list = field(default_factory=list)      # (glyph id, x, y, scale)
    fills: list = field(default_factory=list)     # [(x, y), …] closed polygons (fraction bars)
    strokes: list = field(default_factory=list)   # svg path data in box coordinates (delimiters)

    def shifted(self, dx: float, dy: float) -> "_Box":
        return _Box(self.width, self.ascent + dy, self.descent - dy,
                    [(g, x + dx, y + dy, s) for g, x, y, s in self.uses],
                    [[(x + dx, y + dy) for x, y in poly] for poly in self.fills],
                    [(d, dx + ox, dy + oy, w) for d, ox, oy, w in self.strokes])


def _hbox(boxes: list[_Box], gap: float = 0.0) -> _Box:
    out, x = _Box(), 0.0
    for i, b in enumerate(boxes):
        if i:
            x += gap
        s = b.shifted(x, 0.0)
        out.uses += s.uses
        out.fills += s.fills
        out.strokes += s.strokes
        out.ascent, out.descent = max(out.ascent, b.ascent), max(out.descent, b.descent)
        x += b.width
    out.width = x
    return out


_MATRIX = re.compile(r"(?:\\left\s*(\\\||\\\{|[\[(|.])\s*)?\\begin\{([pbvV]?)matrix\}(.*?)\\end\{\2matrix\}"
                     r"(?:\s*\\right\s*(\\\||\\\}|[\])|.]))?", re.S)
_ENV_DELIMS = {"p": ("(", ")"), "b": ("[", "]"), "v": ("|", "|"), "V": (r"\|", r"\|"), "": (".", ".")}


def _delimiter(kind: str, top: float, bottom: float, right: bool) -> tuple[float, list]:
    """(width, strokes) of a stretched delimiter between ``bottom`` and ``top``."""
    if kind in (".", ""):
        return 0.0, []
    h, w = top - bottom, 30.0
    if kind in ("[", "]"):
        x0, x1 = (w - 6, 6) if right else (6, w - 6)
        d = f"M{x1:.1f} {top:.1f}L{x0:.1f} {top:.1f}L{x0:.1f} {bottom:.1f}L{x1:.1f} {bottom:.1f}"
    elif kind in ("(", ")"):
        w = 24.0 + 0.04 * h
        x0, x1 = (w - 6, 6) if right else (6, w - 6)
        d = f"M{x1:.1f} {top:.1f}Q{x0 - (x1 - x0) * 0.35:.1f} {(top + bottom) / 2:.1f} {x1:.1f} {bottom:.1f}"
    elif kind == "|":
        w = 16.0
        d = f"M8 {top:.1f}L8 {bottom:.1f}"
    elif kind in (r"\|",):
        w = 24.0
        d = f"M7 {top:.1f}L7 {bottom:.1f}M17 {top:.1f}L17 {bottom:.1f}"
    else:                                              # braces: a plain bracket is near enough
        return _delimiter("]" if right else "[", top, bottom, right)
    return w, [(d, 0.0, 0.0, 5.0)]


class MathRenderer:
    """Renders TeX pieces to inline SVG, collecting the glyph outlines they use (:meth:`defs`)."""

    def __init__(self, fontset: str = "cm", prefix: str = "pkm"):
        from matplotlib.font_manager import FontProperties
        from matplotlib.textpath import TextToPath
        self.fontset, self.prefix = fontset, prefix
        self._t2p = TextToPath()
        self._prop = FontProperties(size=_SCALE, math_fontfamily=fontset)
        self._glyph_map: dict = {}          # matplotlib's glyph repr -> (verts, codes)
        self._ids: dict = {}                # glyph repr -> short id
        self.failures: list[str] = []

    # pieces
    def _parse(self, tex: str) -> _Box:
        w, h, d, _, _ = self._t2p.mathtext_parser.parse(f"${tex}$", 72, self._prop)
        info, new, rects = self._t2p.get_glyphs_mathtext(self._prop, f"${tex}$", glyph_map=self._glyph_map,
                                                          return_new_glyphs_only=True)
        self._glyph_map.update(new)
        for rep in new:
            self._ids.setdefault(rep, f"{self.prefix}{len(self._ids)}")
        box = _Box(float(w), float(h - d), float(d))
        box.uses = [(self._ids[g], float(x), float(y), float(s)) for g, x, y, s in info]
        for verts, _codes in rects:
            box.fills.append([(float(x), float(y)) for x, y in verts[:4]])
        return box

    def _matrix(self, body: str, left: str, right: str) -> _Box:
        rows = [r for r in re.split(r"\\\\", body) if r.strip()]
        cells = [[self._text(c.strip()) if c.strip() else _Box() for c in r.split("&")] for r in rows]
        ncol = max(len(r) for r in cells)
        cells = [r + [_Box()] * (ncol - len(r)) for r in cells]
        cw = [max(r[j].width for r in cells) for j in range(ncol)]
        ra = [max([c.ascent for c in r] + [70.0]) for r in cells]
        rd = [max([c.descent for c in r] + [20.0]) for r in cells]
        colsep, rowsep, pad = 80.0, 22.0, 12.0
        height = sum(ra) + sum(rd) + rowsep * (len(cells) - 1)
        top = _AXIS + height / 2
        wl, sl = _delimiter(left, top + pad, top - height - pad, False)
        out = _Box(ascent=top + pad + 4, descent=height - top + pad + 4)
        y, x0 = top, wl + 10.0
        for i, r in enumerate(cells):
            y -= ra[i]
            x = x0
            for j, c in enumerate(r):
                s = c.shifted(x + (cw[j] - c.width) / 2, y)
                out.uses += s.uses
                out.fills += s.fills
                out.strokes += s.strokes
                x += cw[j] + colsep
            y -= rd[i] + rowsep
        inner = sum(cw) + colsep * (ncol - 1)
        wr, sr = _delimiter(right, top + pad, top - height - pad, True)
        out.strokes += sl + [(d, x0 + inner + 10.0 + ox, oy, w) for d, ox, oy, w in sr]
        out.width = x0 + inner + 10.0 + wr
        return out

    def _text(self, tex: str) -> _Box:
        """A piece without matrices; a matrix inside is laid out by :meth:`_matrix`."""
        parts, pos = [], 0
        for m in _MATRIX.finditer(tex):
            if tex[pos:m.start()].strip():
                parts.append(self._parse(tex[pos:m.start()]))
            env = _ENV_DELIMS[m.group(2)]
            parts.append(self._matrix(m.group(3), m.group(1) or env[0], m.group(4) or env[1]))
            pos = m.end()
        if tex[pos:].strip() or not parts:
            parts.append(self._parse(tex[pos:] if tex[pos:].strip() else r"\ "))
        return parts[0] if len(parts) == 1 else _hbox(parts, _GAP)

    # public
    def box(self, tex: str) -> _Box:
        return self._text(normalize(tex))

    def svg(self, tex: str, scale: float = 1.12) -> str:
        """An inline ``<svg>`` of ``tex`` sized in em (its baseline on the text's); on a parse
        failure a ``<span>`` with :func:`unicode_fallback`, the TeX kept in :attr:`failures`."""
        try:
            b = self.box(tex)
        except Exception:                                  # mathtext's ParseFatalException, ValueError
            self.failures.append(tex)
            return f'<span class="math-fallback">{html.escape(unicode_fallback(tex))}</span>'
        pad = 3.0
        W, A, D = b.width + 2 * pad, b.ascent + pad, b.descent + pad
        body = []
        for g, x, y, s in b.uses:
            body.append(f'<use href="#{g}" transform="translate({x + pad:.1f} {A - y:.1f}) scale({s:.3f} {-s:.3f})"/>')
        for poly in b.fills:
            body.append('<path d="M' + "L".join(f"{x + pad:.1f} {A - y:.1f}" for x, y in poly) + 'Z"/>')
        for d, ox, oy, w in b.strokes:
            body.append(f'<path fill="none" stroke="currentColor" stroke-width="{w:g}" '
                        f'transform="translate({ox + pad:.1f} {A - oy:.1f}) scale(1 -1)" d="{d}"/>')
        em = scale / _SCALE
        return (f'<svg class="math" xmlns="http://www.w3.org/2000/svg" role="img" aria-label="{html.escape(tex, quote=True)}" '
                f'width="{W * em:.3f}em" height="{(A + D) * em:.3f}em" viewBox="0 0 {W:.1f} {A + D:.1f}" '
                f'style="vertical-align:{-D * em:.3f}em"><g fill="currentColor">' + "".join(body) + "</g></svg>")

    def defs(self) -> str:
        """One hidden ``<svg>`` holding the outline of every glyph rendered so far ('' when none)."""
        if not self._glyph_map:
            return ""
        from matplotlib.path import Path
        paths = []
        for rep, (verts, codes) in self._glyph_map.items():
            d = []
            if len(verts):
                for pts, code in Path(verts, codes).iter_segments(simplify=False, curves=True):
                    p = " ".join(f"{v:.1f}" for v in pts)
                    d.append({Path.MOVETO: "M", Path.LINETO: "L", Path.CURVE3: "Q", Path.CURVE4: "C"}.get(code, "Z")
                             + ("" if code == Path.CLOSEPOLY else p))
            paths.append(f'<path id="{self._ids[rep]}" d="{"".join(d)}"/>')
        return ('<svg xmlns="http://www.w3.org/2000/svg" width="0" height="0" style="position:absolute" '
                'aria-hidden="true"><defs>' + "".join(paths) + "</defs></svg>")
