"""assist users: the secure profile's users file (services/access.py, docs/security.md).

assist users add alice            # a participant; prints the password made for them
assist users add bob --password-stdin < pw.txt
assist users list
assist users passwd alice         # a new password (the router takes it at its next start)
assist users remove alice
"""

from __future__ import annotations

import argparse
import sys

NAME = "users"
HELP = "manage the secure profile's users (who may connect to a secure router)"
DESCRIPTION = (
    "The users file a secure router (`assist router --secure`) authenticates clients by and "
    "makes its access control from: each user may reach only their own keys. The file: "
    "--file, else $ASSIST_USERS, else ~/.config/assist/users; mode 0600. Passwords are "
    "printed once, when made, and never logged."
)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--file", help="the users file")
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")
    for action, says in (
        ("add", "a new user, with a password made for them (or read from stdin)"),
        ("passwd", "a new password for a user"),
    ):
        sub = actions.add_parser(action, help=says, description=says.capitalize() + ".")
        sub.add_argument("name", help="the user's name (1-64 letters, digits, _ . -)")
        sub.add_argument(
            "--password-stdin",
            action="store_true",
            help="read the password from stdin (12 characters or more) instead of making one",
        )
    remove = actions.add_parser("remove", help="remove a user", description="Remove a user.")
    remove.add_argument("name")
    actions.add_parser("list", help="the users, a name a line", description="The users' names.")


def run(args: argparse.Namespace) -> int:
    from protocols.schema import ProtocolError
    from services.access import (
        RESERVED,
        SERVICES_USER,
        UsersFileError,
        add_user,
        read_users,
        remove_user,
        set_password,
        users_path,
    )

    path = users_path(args.file)
    try:
        if args.action == "list":
            for name in read_users(path):
                print(f"{name}  (the services)" if name == SERVICES_USER else name)
            return 0
        if args.action == "remove":
            remove_user(path, args.name)
            print(f"removed {args.name} from {path} (counts from the router's next start)")
            return 0
        if args.name in RESERVED and args.action == "add":
            raise UsersFileError(f"{args.name} is an identity of the system's own, made for it")
        given = sys.stdin.readline().rstrip("\n") if args.password_stdin else None
        change = add_user if args.action == "add" else set_password
        password = change(path, args.name, given)
    except (UsersFileError, ProtocolError) as exc:
        print(f"assist users: {exc}", file=sys.stderr)
        return 2
    if given is None:
        print(f"{args.name}: {password}")
        print("(shown once: give it to them; the router takes it at its next start)")
    else:
        print(f"{args.action} {args.name}: done (the router takes it at its next start)")
    return 0
