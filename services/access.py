"""The secure profile's access control (issue 29): a users file, the Zenoh access-control
list made from it, and the router's and clients' configurations (docs/security.md).

Zenoh's router is the gate: a client opens its session with a user name and password
(`transport.auth.usrpwd`), and the router's `access_control` lets each authenticated name do
only what its rules allow, default deny. Each participant may put their own inputs, query
their own sessions, models and feedback, read their own states, beliefs, demos, errors and
feedback, hold their own sessions' leases and watch the services' liveliness; nothing under
another user's name, and none of the services' own keys. The services share one identity,
SERVICES_USER, whose rules cover the whole key space. The authenticated name is not handed
to the receiving service (../shared/notes/platform.md): it trusts the key space, which the
rules pin to the name.

The users file is Zenoh's own `dictionary_file`, a `name:password` line each, so the router
reads it as it is. Zenoh's configuration takes no password hash there: the file holds the
passwords in clear, and is kept at mode 0600 (written whole, then renamed). The router reads
it when it starts: a user added, removed or given a new password counts from the router's
next start.
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

from protocols import keys

SERVICES_USER = "assist-services"  # the services' one identity (a reserved user name)
PAGES_USER = "assist-ui"  # the browser pages' server: acts for the participant on each page
EXPERIMENTER_USER = "experimenter"  # the login of the experimenter's page (a users-file line)
RESERVED = (SERVICES_USER, PAGES_USER)
USERS_ENV = "ASSIST_USERS"
PASSWORD_BYTES = 18  # a generated password: 24 URL-safe characters, 144 bits
MESSAGES_ALL = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
]


class UsersFileError(ValueError):
    """A users file that cannot be read or changed as asked, saying why."""


def users_path(given: str | None = None) -> Path:
    """The users file: `given`, else $ASSIST_USERS, else ~/.config/assist/users."""
    if given:
        return Path(given)
    if os.environ.get(USERS_ENV):
        return Path(os.environ[USERS_ENV])
    return Path.home() / ".config" / "assist" / "users"


def read_users(path: Path) -> dict[str, str]:
    """name -> password, in the file's order; an absent file holds nobody."""
    if not path.exists():
        return {}
    users: dict[str, str] = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip():
            continue
        name, sep, password = line.partition(":")
        if not sep or not password:
            raise UsersFileError(f"{path}:{number}: not a name:password line")
        keys.check_name("user", name)
        users[name] = password
    return users


def write_users(path: Path, users: dict[str, str]) -> None:
    """The whole file anew at mode 0600: a temporary file beside it, then renamed over it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{secrets.token_hex(4)}")
    descriptor = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(descriptor, "w") as out:
        out.writelines(f"{name}:{password}\n" for name, password in users.items())
    os.replace(temporary, path)


def new_password() -> str:
    return secrets.token_urlsafe(PASSWORD_BYTES)


def check_password(password: str) -> str:
    if len(password) < 12 or any(c in password for c in ":\n\r") or password != password.strip():
        raise UsersFileError("a password has 12 characters or more, and no ':' or line break")
    return password


def add_user(path: Path, name: str, password: str | None = None) -> str:
    """A new user (or the services' identity) and their password (made if not given)."""
    keys.check_name("user", name)
    users = read_users(path)
    if name in users:
        raise UsersFileError(f"{name!r} is a user already (`assist users passwd` changes it)")
    users[name] = check_password(password) if password else new_password()
    write_users(path, users)
    return users[name]


def set_password(path: Path, name: str, password: str | None = None) -> str:
    users = read_users(path)
    if name not in users:
        raise UsersFileError(f"no user {name!r} in {path}")
    users[name] = check_password(password) if password else new_password()
    write_users(path, users)
    return users[name]


def remove_user(path: Path, name: str) -> None:
    users = read_users(path)
    if name not in users:
        raise UsersFileError(f"no user {name!r} in {path}")
    if name in RESERVED:
        raise UsersFileError(f"{name} is an identity of the system's own: it stays")
    del users[name]
    write_users(path, users)


def services_password(path: Path, name: str = SERVICES_USER) -> str:
    """The services' (or the pages' server's) password, made and kept in the file the first
    time it is asked for."""
    users = read_users(path)
    return users[name] if name in users else add_user(path, name)


def check_login(path: Path, name: str, password: str) -> bool:
    """Whether `password` is `name`'s in the users file (a participant logging in on a
    page); the system's own identities never log in there."""
    import hmac

    users = read_users(path)
    given = password.encode("utf-8", "replace")  # any text: compared as bytes
    if name in RESERVED or name not in users:
        hmac.compare_digest(given, given)  # the same work either way
        return False
    return hmac.compare_digest(users[name].encode(), given)


def access_control(users: list[str], services: list[str]) -> dict:
    """Zenoh's `access_control` for these participants and services: default deny, each
    participant's rules on their own keys (protocols/keys.py `user_access`), the services'
    on every key (`service_access`)."""
    rules, subjects, policies = [], [], []
    for user in users:
        if user == SERVICES_USER:
            continue
        own = keys.pages_access(services) if user == PAGES_USER else keys.user_access(user)
        grants = [
            ("put", ["put"], "ingress", own["put"]),
            # the services' subscriptions made known to her publishers (a client publisher
            # sends only where a subscriber is declared)
            ("heard", ["declare_subscriber"], "egress", own["heard"]),
            ("query", ["query"], "ingress", own["query"]),
            ("reply", ["reply"], "egress", own["query"]),
            ("subscribe", ["declare_subscriber"], "ingress", own["read"]),
            ("deliver", ["put"], "egress", own["read"]),
            ("lease", ["liveliness_token"], "ingress", own["lease"]),
            (
                "watch",
                ["declare_liveliness_subscriber", "liveliness_query"],
                "ingress",
                own["watch"],
            ),
            ("watched", ["liveliness_token", "reply"], "egress", own["watch"]),
        ]
        for what, messages, flow, key_exprs in grants:
            rules.append(_rule(f"{user}.{what}", messages, [flow], key_exprs))
        subjects.append({"id": user, "usernames": [user]})
        policies.append({"rules": [f"{user}.{g[0]}" for g in grants], "subjects": [user]})
    everything = keys.service_access(services)
    rules.append(_rule("services", MESSAGES_ALL, ["ingress", "egress"], everything))
    subjects.append({"id": "services", "usernames": [SERVICES_USER]})
    policies.append({"rules": ["services"], "subjects": ["services"]})
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def _rule(rule_id: str, messages: list[str], flows: list[str], key_exprs: list[str]) -> dict:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": flows,
        "permission": "allow",
        "key_exprs": key_exprs,
    }


def router_config(
    path: Path,
    listen: list[str],
    services: list[str],
    enforce: bool = True,
    tls: Path | None = None,
):
    """A router's zenoh.Config: listening on `listen`, authenticating by the users file,
    its access control made from it (the services' identity added if missing); `enforce`
    False leaves the access control out (every authenticated client reaches every key: what
    `assist bench isolation --open` compares with); `tls`, assist certs' folder, for
    `tls/` endpoints."""
    import zenoh

    from services.bus import LOGGED_IN_SETTINGS, OWN_SETTINGS

    services_password(path)
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps(listen))
    for key, value in {**OWN_SETTINGS, **LOGGED_IN_SETTINGS}.items():
        config.insert_json5(key, value)
    auth = {"user": "router", "password": new_password(), "dictionary_file": str(path.resolve())}
    config.insert_json5("transport/auth/usrpwd", json.dumps(auth))
    if tls is not None:
        from services.certs import tls_link

        config.insert_json5("transport/link/tls", json.dumps(tls_link(tls, router=True)))
    if enforce:
        acl = access_control(list(read_users(path)), services)
        config.insert_json5("access_control", json.dumps(acl))
    return config


def login(config, path: Path, name: str | None = None) -> None:
    """A client's config made to log in with a line of `path`: `name`'s; with no name, the
    file's one line, or the services' in a users file."""
    users = read_users(path)
    if not users:
        raise UsersFileError(f"{path}: no name:password line to log in with")
    if name is None:
        name = next(iter(users)) if len(users) == 1 else SERVICES_USER
    if name not in users:
        raise UsersFileError(f"{path}: no line for {name!r} to log in with")
    authenticate(config, name, users[name])


def authenticate(config, name: str, password: str) -> None:
    """A client's config made to open its session as `name`."""
    config.insert_json5("transport/auth/usrpwd", json.dumps({"user": name, "password": password}))
