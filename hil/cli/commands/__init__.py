"""CLI subcommands of `fourwics`: one module each, exposing ``register(subparsers)``."""
