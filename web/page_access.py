"""Who may use a page served off loopback: the holder of the token, or a browser that opened the link.

A page bound to any address but loopback (`calibrate web --host`, `siwnet-stream --http`)
starts only with a token (the commands read it from `--token-file`; PageServer refuses to
start without one). Every request must then carry the token (`Authorization: Bearer TOKEN`)
or the session cookie a browser gets by opening the one-time link printed at start
(`/login?code=...`; a used code is spent, and the link for the next browser is printed).
Tokens, codes and cookies are compared in constant time. Loopback pages keep the Host check
of http_server.py (and ask for the token as well when one is given).

The pages are plain HTTP: TLS belongs to a reverse proxy in front (docs/stream.md).
"""

from __future__ import annotations

import hmac
import ipaddress
import os
import secrets
import threading
from collections.abc import Callable
from http.cookies import CookieError, SimpleCookie
from pathlib import Path
from urllib.parse import quote

from siwnet.regular_files import open_regular

MIN_TOKEN_CHARACTERS = 16
MAX_TOKEN_FILE_BYTES = 4096
COOKIE_NAME = "siwnet_session"
LOGIN_PATH = "/login"


class TokenFileError(ValueError):
    """A token file that cannot serve as the page's token; one line saying what to do."""


def is_loopback(host: str) -> bool:
    """True for localhost and the loopback addresses (127.0.0.0/8, ::1): only this machine can connect."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def read_token(path: str | os.PathLike[str]) -> str:
    """The token in FILE (its one line, whitespace around it ignored); TokenFileError if it is no good token."""
    try:
        with open_regular(path, "rb") as stream:
            data: bytes = stream.read(MAX_TOKEN_FILE_BYTES + 1)
    except OSError as error:
        raise TokenFileError(f"{path}: cannot be read ({error.strerror or error})") from None
    if len(data) > MAX_TOKEN_FILE_BYTES:
        raise TokenFileError(f"{path}: larger than {MAX_TOKEN_FILE_BYTES} bytes; expected one token")
    try:
        token = data.decode("ascii").strip()
    except UnicodeDecodeError:
        raise TokenFileError(f"{path}: expected a token of printable ASCII characters") from None
    if len(token) < MIN_TOKEN_CHARACTERS or not all(33 <= ord(c) < 127 for c in token):
        raise TokenFileError(
            f"{path}: expected one token of at least {MIN_TOKEN_CHARACTERS} printable "
            "characters, no spaces (e.g. `openssl rand -hex 32 > FILE`)"
        )
    return token


class PageAccess:
    """The token check of one page server: bearer token, one-time login codes and the session cookie."""

    def __init__(self, token: str, announce: Callable[[str], None] | None = None):
        """announce(code): told each new one-time login code after the first (`code`), which the command
        prints with the page's address once it listens."""
        self._token = token.encode("ascii")
        self._cookie = secrets.token_urlsafe(32).encode("ascii")  # one per server run: a restart logs every page out
        self.announce = announce
        self._lock = threading.Lock()
        self._code = secrets.token_urlsafe(24).encode("ascii")

    @property
    def code(self) -> str:
        """The current one-time login code."""
        with self._lock:
            return self._code.decode("ascii")

    def new_code(self) -> str:
        """A fresh one-time login code (the previous one is spent), announced."""
        code = secrets.token_urlsafe(24)
        with self._lock:
            self._code = code.encode("ascii")
        if self.announce is not None:
            self.announce(code)
        return code

    def allows(self, authorization: str | None, cookie_header: str | None) -> bool:
        """True when the request carries the token (Bearer) or the session cookie."""
        if authorization is not None:
            scheme, _, value = authorization.strip().partition(" ")
            if scheme.lower() == "bearer" and _same(value.strip(), self._token):
                return True
        return _same(_cookie_value(cookie_header), self._cookie)

    def login(self, code: str) -> str | None:
        """The Set-Cookie value for a browser that gives the current one-time code (which is then spent); None
        for any other code. A new link is announced after each use, so that the next browser gets one."""
        with self._lock:
            valid = bool(self._code) and _same(code, self._code)
            if valid:
                self._code = b""
        if not valid:
            return None
        self.new_code()
        return f"{COOKIE_NAME}={self._cookie.decode('ascii')}; Path=/; HttpOnly; SameSite=Strict"


def page_lines(url: str, host: str, token_file: Path, access: PageAccess, name: str) -> list[str]:
    """What a command prints when its page serves with a token: the warning (off loopback) and the link."""
    lines = []
    if not is_loopback(host):
        lines.append(
            f"warning: the {name} listens on {host}, which other machines reach: every request needs the "
            f"token of {token_file}; it is plain HTTP, so put TLS in front of it (a reverse proxy)"
        )
    lines.append(f"{name}: one-time login link {login_link(url, access.code)}")
    return lines


def login_link(base_url: str, code: str) -> str:
    """The one-time link for a page at base_url ("http://host:port/")."""
    return f"{base_url.rstrip('/')}{LOGIN_PATH}?code={quote(code)}"


def _same(given: str | None, expected: bytes) -> bool:
    """Constant-time comparison (in the length of the expected value) of untrusted text with a secret."""
    if given is None:
        return False
    try:
        data = given.encode("ascii")
    except UnicodeEncodeError:
        return False
    return hmac.compare_digest(data, expected)


def _cookie_value(header: str | None) -> str | None:
    if not header:
        return None
    cookies: SimpleCookie = SimpleCookie()
    try:
        cookies.load(header)
    except CookieError:
        return None
    morsel = cookies.get(COOKIE_NAME)
    return None if morsel is None else morsel.value
