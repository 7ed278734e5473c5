"""Escaped text: one printable line of UTF-8 for any file name, and back to the same name."""

from __future__ import annotations

import os
import random

import pytest

from siwnet.text_escape import escape_text, unescape_text

# Characters that file names and hostile camera names hold: controls, undecodable bytes,
# backslashes, bidirectional overrides, line separators, non-ASCII letters, astral symbols.
ALPHABET = [
    "a",
    "Z",
    "0",
    ".",
    "/",
    "\\",
    "x",
    "u",
    "=",
    "é",
    "ü",
    "雪",
    "\U0001f697",
    "\r",
    "\n",
    "\t",
    "\x1b",
    "\x7f",
    "\x00",
    "\x85",
    "\u202e",
    "\u2028",
    "\ufeff",
    "\udcff",
    "\udc80",
    "\ud800",
    "\U000e0001",
]


def test_every_text_round_trips_and_is_one_printable_line_of_utf8():
    rng = random.Random(12)
    for _ in range(3000):
        text = "".join(rng.choice(ALPHABET) for _ in range(rng.randint(0, 12)))
        escaped = escape_text(text)
        assert unescape_text(escaped) == text, text
        assert escaped.isprintable(), escaped  # no control, format, separator or surrogate left
        escaped.encode("utf-8")  # strict: raises for any lone surrogate


def test_non_utf8_bytes_of_a_file_name_are_written_as_backslash_x():
    name = os.fsdecode(b"r/b\xffx\rc.jpg")
    assert escape_text(name) == "r/b\\xffx\\x0dc.jpg"
    assert os.fsencode(unescape_text("r/b\\xffx\\x0dc.jpg")) == b"r/b\xffx\rc.jpg"
    assert escape_text("C:\\frames\\a.jpg") == "C:\\\\frames\\\\a.jpg"  # a backslash is escaped itself
    assert escape_text("Straße/雪.jpg") == "Straße/雪.jpg"  # readable names stay as they are
    assert escape_text("x\u202egpj.exe") == "x\\u202egpj.exe"  # a right-to-left override cannot hide the suffix


@pytest.mark.parametrize("text", ["a\\", "a\\q", "\\x4", "\\u12", "\\U00110000"])
def test_a_backslash_that_starts_no_escape_is_refused(text):
    with pytest.raises(ValueError):
        unescape_text(text)
