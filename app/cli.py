"""The ``fourdeform`` command: the core engine's train/frame/frames/animate/score (offline,
or through a service with ``--server``) plus ``serve``."""

from __future__ import annotations

import sys


def _serve(args) -> int:
    from .embedded import serve

    return serve(host=args.host, port=args.port, data_dir=args.data_dir)


def main(argv: list[str] | None = None) -> int:
    # Imported here, not above, so that a Ctrl-C while they load is caught like one later.
    try:
        from core import cli as core_cli

        from . import remote
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    parser = core_cli.build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    # train, frame, frames, animate and score also run against a service (MODEL is then a
    # sequence id).
    for name, twin in (("train", remote.train), ("frame", remote.frame),
                       ("frames", remote.frames), ("animate", remote.animate),
                       ("score", remote.score)):
        command = sub.choices[name]
        remote.add_server_options(command, name)
        command.set_defaults(func=remote.either(command.get_default("func"), twin))
    s = sub.add_parser("serve", help="run the API and a worker on this machine (embedded)")
    s.add_argument("--host", default="127.0.0.1")
    s.add_argument("--port", type=int, default=8000)
    s.add_argument("--data-dir", default="./fourdeform-data")
    s.set_defaults(func=_serve)
    return core_cli.main(argv, parser)


if __name__ == "__main__":
    sys.exit(main())
