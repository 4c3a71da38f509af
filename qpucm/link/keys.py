"""CURVE key files of the link: a key pair per end, and the server's list of allowed clients.

A key is a CURVE (Curve25519) key in Z85 text, 40 characters (ZeroMQ's RFC 32). Every file
is lines of ``KIND KEY [NAME]``, ``#`` starting a comment line:

* a **key pair** file (``qpucm keys OUT`` writes ``OUT``, mode 0600) holds one
  ``public-key`` and one ``secret-key`` line. It is refused when group or others may read it,
  as ssh refuses a private key;
* a **public key** file (``OUT.pub``, written beside it) holds the ``public-key`` line alone;
* the **allowed clients** file is ``public-key`` lines, one per client, with a name for the
  log: ``cat alice.pub bob.pub > clients.keys`` makes one.

The server needs its pair and the allowed clients; a client needs its pair and the server's
public key (:class:`ClientKeys`).
"""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass
from pathlib import Path

import zmq

from qpucm.exceptions import ConfigError

__all__ = [
    "MAX_KEY_FILE_BYTES",
    "ClientKeys",
    "KeyFolder",
    "KeyPair",
    "ServerKeys",
    "read_allowed_keys",
    "read_key_pair",
    "read_public_key",
    "write_key_pair",
]

Z85_CHARS = frozenset(
    "0123456789abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ.-:+=^!/*?&<>()[]{}@%$#"
)
KEY_LENGTH = 40
PUBLIC, SECRET = "public-key", "secret-key"
#: A key file larger than this is not a key file (an allowed list of ~10,000 clients fits).
MAX_KEY_FILE_BYTES = 1 << 20


@dataclass(frozen=True)
class KeyPair:
    """A CURVE key pair, Z85 text (40 ASCII bytes each)."""

    public: bytes
    secret: bytes
    name: str = ""


@dataclass(frozen=True)
class ClientKeys:
    """What a client needs: its own pair and the server's public key (Z85)."""

    pair: KeyPair
    server_public: bytes

    @classmethod
    def from_files(
        cls, key_file: str | os.PathLike[str], server_key_file: str | os.PathLike[str]
    ) -> ClientKeys:
        """Read the client's pair and the server's public key (a ``.pub`` or a pair file)."""
        return cls(read_key_pair(key_file, "--link-key"), read_public_key(server_key_file))


@dataclass(frozen=True)
class ServerKeys:
    """What a server needs: its pair and the allowed clients' public keys -> their names."""

    pair: KeyPair
    allowed: dict[bytes, str]

    @classmethod
    def from_files(
        cls, key_file: str | os.PathLike[str], clients_file: str | os.PathLike[str]
    ) -> ServerKeys:
        return cls(read_key_pair(key_file, "--keys"), read_allowed_keys(clients_file))


def write_key_pair(path: str | os.PathLike[str], name: str | None = None) -> KeyPair:
    """Make a CURVE key pair; write it to ``path`` (mode 0600) and its public key to
    ``path.pub`` (mode 0644). Neither file may exist already: nothing is overwritten.

    Raises:
        ConfigError: (``OUT``) a file is there already, or it cannot be written.
    """
    out = Path(path)
    pub = out.with_name(out.name + ".pub")
    for p in (out, pub):
        if p.exists() or p.is_symlink():
            raise ConfigError("OUT", f"{p} exists; key files are never overwritten")
    public, secret = zmq.curve_keypair()
    pair = KeyPair(public, secret, name or out.stem)
    label = _name_field(pair.name)
    _create(
        out,
        0o600,
        f"# qpucm link key pair (CURVE, Z85): keep it secret\n"
        f"{PUBLIC} {public.decode()}{label}\n{SECRET} {secret.decode()}\n",
    )
    try:
        _create(pub, 0o644, f"{PUBLIC} {public.decode()}{label}\n")
    except ConfigError:
        out.unlink()
        raise
    return pair


def _name_field(name: str) -> str:
    clean = "".join(c for c in name if c.isprintable() and not c.isspace())[:64]
    return f" {clean}" if clean else ""


def _create(path: Path, mode: int, text: str) -> None:
    """Write ``text`` to a new file created with ``mode`` (O_EXCL: never an existing one)."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, mode)
    except OSError as err:
        raise ConfigError("OUT", f"cannot create {path}: {err.strerror}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(text)


def read_key_pair(path: str | os.PathLike[str], field: str = "key file") -> KeyPair:
    """The pair in a key pair file; its secret must match its public key.

    Raises:
        ConfigError: (``field``) missing, readable by others, malformed, or inconsistent.
    """
    p = Path(path)
    lines = _key_lines(p, field)
    mode = stat.S_IMODE(p.stat().st_mode)
    if mode & 0o077:
        raise ConfigError(
            field, f"{p} is mode {mode:04o}: a secret key must be 0600 (chmod 600 {p})"
        )
    kinds = {kind: (key, name) for kind, key, name in lines}
    if len(lines) != 2 or set(kinds) != {PUBLIC, SECRET}:
        raise ConfigError(field, f"{p} must hold one {PUBLIC} and one {SECRET} line")
    public, name = kinds[PUBLIC]
    secret = kinds[SECRET][0]
    if zmq.curve_public(secret) != public:
        raise ConfigError(field, f"{p}: the secret key does not match the public key")
    return KeyPair(public, secret, name or p.stem)


def read_public_key(path: str | os.PathLike[str], field: str = "--link-server-key") -> bytes:
    """The public key of a ``.pub`` file or of a key pair file (Z85)."""
    p = Path(path)
    keys = [key for kind, key, _ in _key_lines(p, field) if kind == PUBLIC]
    if len(keys) != 1:
        raise ConfigError(field, f"{p} must hold exactly one {PUBLIC} line, has {len(keys)}")
    return keys[0]


def read_allowed_keys(path: str | os.PathLike[str], field: str = "--clients") -> dict[bytes, str]:
    """The allowed clients: public key (Z85) -> name (the key's first 8 characters if none).

    Raises:
        ConfigError: (``field``) missing, empty, a secret key in it, or a malformed line.
    """
    p = Path(path)
    allowed: dict[bytes, str] = {}
    for kind, key, name in _key_lines(p, field):
        if kind != PUBLIC:
            raise ConfigError(field, f"{p} holds a {kind}: list public keys only (the .pub files)")
        allowed[key] = name or key[:8].decode()
    if not allowed:
        raise ConfigError(field, f"{p} lists no client key")
    return allowed


def _key_lines(path: Path, field: str) -> list[tuple[str, bytes, str]]:
    """(kind, key, name) of every non-comment line of a key file."""
    try:
        with open(path, "rb") as f:
            data = f.read(MAX_KEY_FILE_BYTES + 1)
    except OSError as err:
        raise ConfigError(field, f"cannot read {path}: {err.strerror}") from None
    if len(data) > MAX_KEY_FILE_BYTES:
        raise ConfigError(
            field, f"{path} is larger than {MAX_KEY_FILE_BYTES} bytes: not a key file"
        )
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ConfigError(field, f"{path} is not ASCII text: not a key file") from None
    out = []
    for number, line in enumerate(text.splitlines(), 1):
        words = line.split()
        if not words or words[0].startswith("#"):
            continue
        out.append(_key_line(words, f"{path}, line {number}", field))
    return out


def _key_line(words: list[str], where: str, field: str) -> tuple[str, bytes, str]:
    if len(words) not in (2, 3) or words[0] not in (PUBLIC, SECRET):
        raise ConfigError(field, f"{where}: expected '{PUBLIC} KEY [NAME]' or '{SECRET} KEY'")
    key = words[1]
    if len(key) != KEY_LENGTH or not set(key) <= Z85_CHARS:
        raise ConfigError(field, f"{where}: a key is {KEY_LENGTH} Z85 characters")
    return words[0], key.encode("ascii"), words[2] if len(words) == 3 else ""


@dataclass(frozen=True)
class KeyFolder:
    """A server's key files and its clients' in one folder (tests, :class:`ServerProcess`):
    ``server.key`` (+ ``.pub``), ``NAME.key`` (+ ``.pub``) per client, and ``clients.keys``
    listing the clients' public keys."""

    folder: Path

    @property
    def server_key(self) -> Path:
        return self.folder / "server.key"

    @property
    def server_public(self) -> Path:
        return self.folder / "server.key.pub"

    @property
    def clients(self) -> Path:
        return self.folder / "clients.keys"

    def client_key(self, name: str = "client") -> Path:
        return self.folder / f"{name}.key"

    def client_keys(self, name: str = "client") -> ClientKeys:
        return ClientKeys.from_files(self.client_key(name), self.server_public)

    def server_keys(self) -> ServerKeys:
        return ServerKeys.from_files(self.server_key, self.clients)

    @classmethod
    def create(
        cls, folder: str | os.PathLike[str], clients: tuple[str, ...] = ("client",)
    ) -> KeyFolder:
        """Write a server's pair and one pair per client name into ``folder`` (made if
        needed); nothing there may exist already."""
        keys = cls(Path(folder))
        keys.folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        write_key_pair(keys.server_key, "server")
        lines = []
        for name in clients:
            write_key_pair(keys.client_key(name), name)
            lines.append(keys.client_key(name).with_suffix(".key.pub").read_text("ascii"))
        _create(keys.clients, 0o644, "".join(lines))
        return keys
