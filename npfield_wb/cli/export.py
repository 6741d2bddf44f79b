"""`npfield-wb export`: the learned field as portable files (CasADi, C, ONNX, JSON)."""

from __future__ import annotations

from pathlib import Path

from npfield_wb.cli.common import add_json, emit

NAME = "export"
HELP = "write the learned field as a CasADi function, C, ONNX models and a JSON description"


def add(sub) -> None:
    p = sub.add_parser(NAME, help=HELP)
    p.add_argument("--model", type=Path, help="NPField checkpoint (default: the shipped model)")
    p.add_argument("--out", type=Path, required=True, help="folder for the files")
    p.add_argument(
        "--no-onnx", action="store_true", help="skip the ONNX models (no onnx package needed)"
    )
    add_json(p)
    p.set_defaults(run=run)


def run(args) -> None:
    from npfield_wb.potential.field_export import export_field
    from npfield_wb.potential.npfield import NPField

    files = export_field(NPField(args.model), args.out, onnx=not args.no_onnx)
    emit({"files": files}, args.json, f"exported {len(files)} files to {args.out}")
