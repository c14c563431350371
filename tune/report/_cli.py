"""`diffsim report MODEL.json [--gains GAINS.json] -o report.html`: one self-contained page."""

from __future__ import annotations

import argparse

HELP = "write a self-contained HTML report of an identified model (and its tuned gains)"
COMPILES = True  # runs JAX programs: the persistent compilation cache (diffsim/_cli/_cache.py)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("model", metavar="MODEL.json", help="from diffsim identify")
    parser.add_argument("--gains", metavar="GAINS.json", help="from diffsim tune: a gains section")
    parser.add_argument("-o", "--output", required=True, metavar="report.html")
    parser.add_argument("--force", action="store_true", help="replace an existing output")


def run(args: argparse.Namespace) -> int:
    from diffsim._errors import InputError
    from diffsim._files import atomic_open, check_writable, read_json
    from diffsim.documents.gains import read_gains
    from diffsim.documents.posterior import read_samples

    check_writable(args.output, force=args.force)
    document = read_json(args.model, "model")
    if not isinstance(document.get("parameters"), dict) or not document["parameters"]:
        raise InputError("'parameters' must be a non-empty object", path=args.model)
    from diffsim.documents.model import check_report_document

    # parse_model's checks (every other reader's), then the schema of the rest it reads
    check_report_document(document, path=args.model)
    from ._gains import gains_section
    from ._sections import model_report

    gains = gains_section(read_gains(args.gains), document) if args.gains else None
    html = model_report(document, samples=read_samples(args.model, document), gains=gains)
    with atomic_open(args.output, "w", force=args.force) as f:
        f.write(html)
    from diffsim._cli._text import printable

    print(printable(f"wrote {args.output}"))
    return 0
