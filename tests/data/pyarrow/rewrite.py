"""Rewrites cito's moments and ensemble tables as pandas/polars/pyarrow would.

The fixture of tests/schema_readers.rs. The originals were written by cito itself
(`cito moments` and `cito run`, commands below); this script reads them with
pyarrow and writes them back with the types such tools produce: integer columns
(`step`, `n_paths`, `n_failed`) as Int64 instead of UInt64, one value column as
float32, every column nullable, the footer metadata (`cito.*`) kept. The readers
must give the same numbers as from the originals. It also writes a start-point
grid for `cito expect --grid` with an Int64 and a float32 column.

Regenerate (from the repository root, pyarrow installed):

    cito moments data/scenarios/paper-quadratic-target.toml --steps 40 \
        --out tests/data/pyarrow/moments.parquet
    cito run data/scenarios/paper-quadratic-target.toml --sampler weighted \
        --paths 200 --seed 7 --steps 40 --quiet \
        --out tests/data/pyarrow/ensemble.parquet
    python3 tests/data/pyarrow/rewrite.py
"""

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

HERE = Path(__file__).resolve().parent

# file stem -> (columns cast to Int64, columns cast to float32)
REWRITES = {
    "moments": (["step"], ["pred_mean_x1"]),
    "ensemble": (["step", "n_paths", "n_failed"], ["cov_x1_x2"]),
}


def rewrite(stem: str, to_int64: list[str], to_float32: list[str]) -> None:
    table = pq.read_table(HERE / f"{stem}.parquet")
    fields = []
    for field in table.schema:
        if field.name in to_int64:
            kind = pa.int64()
        elif field.name in to_float32:
            kind = pa.float32()
        else:
            kind = field.type
        fields.append(pa.field(field.name, kind, nullable=True))
    schema = pa.schema(fields, metadata=table.schema.metadata)
    out = table.cast(schema)
    pq.write_table(out, HERE / f"{stem}-pyarrow.parquet", compression="snappy")


def grid() -> None:
    """Start points (0, 0.5) and (1, -0.25) of the two-state paper scenarios."""
    table = pa.table(
        {
            "x1": pa.array([0, 1], type=pa.int64()),
            "x2": pa.array([0.5, -0.25], type=pa.float32()),
        }
    )
    pq.write_table(table, HERE / "grid-pyarrow.parquet", compression="snappy")


def main() -> None:
    for stem, (to_int64, to_float32) in REWRITES.items():
        rewrite(stem, to_int64, to_float32)
    grid()


if __name__ == "__main__":
    main()
