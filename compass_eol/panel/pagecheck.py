"""What a screen of the panel shows, checked as a reader would: text in the page's language, none of it cut.

``out_of_view`` lists what a screen must show without scrolling (its act, what it says) and does not.
``untranslated`` lists the words on screen that are in no catalogue value of the page's language and in
none of the run's own data (serials, station, recipe, operator, numbers): an English word left in a German
or Chinese screen is one. ``clipped`` lists the visible elements whose text does not fit their box. The
screenshots command and the browser tests share both (tests/test_panel_screens.py).
"""

from __future__ import annotations

import re

from .i18n import catalogue

#: A screen's tokens; only the ones of letters alone (three or more) are words of a language: an
#: identifier (heading_rmse_static, SIM000001, 0x30, v0.2.0) is data in every language. The unit names and
#: verdicts a catalogue keeps as they are in every language are in its values.
TOKEN = re.compile(r"[\w.'-]+")
WORD = re.compile(r"[A-Za-z][A-Za-z'-]{2,}")


def _words(text: str) -> list[str]:
    return [t for t in TOKEN.findall(text) if WORD.fullmatch(t.strip("'.-"))]

#: The text of every visible element that has its own text (not its children's), and the elements whose
#: text overflows their box, hidden or spilling (a block's scroll width over its client width, or an
#: element past the edges of its parent).
_VISIBLE_TEXT = """
const out = [];
const walk = document.createTreeWalker(document.body, NodeFilter.SHOW_TEXT);
for (let n = walk.nextNode(); n; n = walk.nextNode()) {
  const el = n.parentElement;
  if (!el || !n.textContent.trim() || el.closest('script,style,[hidden],option,[data-record]')) continue;
  const r = el.getBoundingClientRect(), cs = getComputedStyle(el);
  if (!r.width || !r.height || cs.visibility === 'hidden' || cs.display === 'none') continue;
  out.push(n.textContent.trim());
}
return out;
"""

_CLIPPED = """
const out = [];
for (const el of document.body.querySelectorAll('*')) {
  if (el.closest('[hidden],script,style,svg,canvas,select,input,textarea,option')) continue;
  const own = Array.from(el.childNodes).some(n => n.nodeType === 3 && n.textContent.trim());
  if (!own) continue;
  const cs = getComputedStyle(el), r = el.getBoundingClientRect();
  if (!r.width || !r.height || cs.visibility === 'hidden') continue;
  // a block's text wider than its box: cut off, or (overflow visible) spilling out of it, as bad to a reader
  const cut = cs.display !== 'inline' && el.scrollWidth > el.clientWidth + 1;
  const p = el.parentElement && el.parentElement.getBoundingClientRect();
  const past = p && p.width && (r.right > p.right + 1 || r.left < p.left - 1);
  if (cut || past) out.push((el.id || el.className || el.tagName) + ': ' + el.textContent.trim());
}
return out;
"""


def visible_texts(d) -> list[str]:
    return d.execute_script(_VISIBLE_TEXT)


#: What every language shows as it is: the verdicts (the codes the record, the report and the MES carry),
#: the program's name and the units of the measurements.
CODES = ("PASS", "FAIL", "ERROR", "ABORTED", "WRONG UNIT", "REFUSED", "compass-eol", "deg", "dps", "uT", "Hz")


def untranslated(d, language: str, data: tuple[str, ...] = ()) -> list[str]:
    """Words on the screen in neither the ``language``'s catalogue values nor ``data`` nor CODES (for English:
    none), and any catalogue key shown raw. An element marked ``data-record`` (a verdict's reason, a device's
    own line) is the record's text."""
    keys = set(catalogue("en"))         # a key on screen is a text the page's catalogue did not have
    if language == "en":
        return [f"{k} (a catalogue key, untranslated)" for text in visible_texts(d) for k in TOKEN.findall(text)
                if k in keys]
    allowed = {w.strip("'.-").lower() for value in catalogue(language).values() for w in _words(value)}
    allowed |= {w.strip("'.-").lower() for text in data + CODES for w in _words(text)}
    found = []
    for text in visible_texts(d):
        found += [f"{w} (in {text[:60]!r})" for w in _words(text) if w.strip("'.-").lower() not in allowed]
        found += [f"{k} (a catalogue key, untranslated)" for k in TOKEN.findall(text) if k in keys]
    return found


def clipped(d) -> list[str]:
    return d.execute_script(_CLIPPED)


#: What each screen of the tour must show without scrolling: its act and what it says.
IN_VIEW = {"ready": ("#serial",), "refused": ("#serial", "#ready-msg"),
           "prompt": ("#confirm", "#prompt-text"), "armed": ("#start-hold",),
           "pass": ("#banner", "#next"), "fail": ("#banner", "#done-reason", "#next"),
           "down": ("#down-say", "#tech summary"), "pin-refused": ("#tech-msg", "#tech-pin"),
           "technician": ("#tech-reset", "#tech-check", "#tech-sign-out")}


def out_of_view(d, screen: str) -> list[str]:
    """The elements ``screen`` (a tour's shot name less its language) must show that are not all inside the
    window: below the fold, or hidden."""
    out = []
    for sel in IN_VIEW.get(screen, ()):
        inside = d.execute_script(
            "const e = document.querySelector(arguments[0]); if (!e) return false;"
            "const r = e.getBoundingClientRect();"
            "return r.width > 0 && r.height > 0 && r.top >= 0 && r.bottom <= window.innerHeight", sel)
        if not inside:
            out.append(f"{sel}: not on screen without scrolling")
    return out
