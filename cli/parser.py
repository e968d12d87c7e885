"""The argument parser every `assist` command uses: a flag it does not know is an error in
that command's own usage (not the top level's), with the closest flag it has suggested, and
a mistyped command or choice gets the closest one named too."""

from __future__ import annotations

import argparse
import difflib


class Parser(argparse.ArgumentParser):
    def parse_known_args(self, args=None, namespace=None):
        parsed, extras = super().parse_known_args(args, namespace)
        if extras:  # ours to report: a subcommand's parser sees its own flags first
            self.error(unknown_message(extras, self.option_strings()))
        return parsed, extras

    def option_strings(self) -> list[str]:
        return [o for action in self._actions for o in action.option_strings]

    def _check_value(self, action, value):
        if action.choices is not None and value not in action.choices:
            close = difflib.get_close_matches(str(value), [str(c) for c in action.choices], 1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            shown = ", ".join(map(repr, action.choices))
            raise argparse.ArgumentError(
                action, f"invalid choice: {value!r} (choose from {shown}){hint}"
            )
        super()._check_value(action, value)


def unknown_message(extras: list[str], known: list[str]) -> str:
    """'unrecognized arguments: --quik (did you mean --quick?)'."""
    words = []
    for extra in extras:
        flag = extra.split("=", 1)[0]
        close = difflib.get_close_matches(flag, known, 1, 0.6) if flag.startswith("-") else []
        words.append(f"{extra} (did you mean {close[0]}?)" if close else extra)
    return f"unrecognized arguments: {' '.join(words)}"
