"""Text that is safe to write to a file or a terminal, and reads back to the same text.

File names on Linux are bytes: they may hold a carriage return, an escape sequence or
bytes that are not UTF-8 (which Python holds as lone surrogates, U+DC80 to U+DCFF, by
`os.fsdecode`). Written raw, such a name breaks a line-based file, cannot be encoded as
UTF-8 at all, or drives the terminal that prints it. `escape_text` writes them with
backslash escapes, and `unescape_text` undoes it exactly:

- `\\\\` is a backslash;
- `\\xHH` is the byte HH of the name: a control character (HH below 80: tab, CR, LF, ESC,
  DEL, ...) or a byte that is not UTF-8 (HH 80 to ff);
- `\\uHHHH` / `\\UHHHHHHHH` is a Unicode control, format (bidirectional overrides,
  zero-width) or separator character, or a surrogate outside the byte range.

Every other character is written as it is, so ordinary names, non-ASCII included, stay
readable. The same escape prints camera names and other untrusted text in one line.
"""

from __future__ import annotations

import re
import unicodedata

_UNESCAPE = re.compile(r"\\(\\|x[0-9a-fA-F]{2}|u[0-9a-fA-F]{4}|U[0-9a-fA-F]{8})")
_ESCAPED_CATEGORIES = ("Cc", "Cf", "Cs", "Zl", "Zp")


def escape_text(text: str) -> str:
    """`text` with backslashes, control characters and undecodable bytes escaped."""
    if text.isprintable() and "\\" not in text:
        return text  # the common case, without a loop in Python
    return "".join(_escape_character(character) for character in text)


def _escape_character(character: str) -> str:
    code = ord(character)
    if character == "\\":
        return "\\\\"
    if code < 0x20 or code == 0x7F:
        return f"\\x{code:02x}"
    if 0xDC80 <= code <= 0xDCFF:  # a byte that is not UTF-8, as os.fsdecode holds it
        return f"\\x{code - 0xDC00:02x}"
    if unicodedata.category(character) in _ESCAPED_CATEGORIES:
        return f"\\u{code:04x}" if code <= 0xFFFF else f"\\U{code:08x}"
    return character


def unescape_text(text: str) -> str:
    """The text `escape_text` was given; ValueError for a backslash that starts no escape."""
    if "\\" not in text:
        return text
    if _UNESCAPE.sub("", text).count("\\"):
        raise ValueError(f"{text!r}: a backslash that starts no escape (\\\\, \\xHH, \\uHHHH)")
    return _UNESCAPE.sub(_unescape_match, text)


def _unescape_match(match: re.Match) -> str:
    escape = match.group(1)
    if escape == "\\":
        return "\\"
    code = int(escape[1:], 16)
    if escape[0] == "x":
        return chr(code) if code < 0x80 else chr(0xDC00 + code)
    if code > 0x10FFFF:
        raise ValueError(f"\\{escape}: not a Unicode code point")
    return chr(code)
