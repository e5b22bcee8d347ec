"""Subcommands of `mapfly`: each module defines `add_parser(subparsers)` registering a parser whose `run`
default (set with `parser.set_defaults(run=run)`) takes the parsed args and returns an exit code.
Modules whose names start with `_` are shared helpers, not commands."""
