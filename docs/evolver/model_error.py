"""Writes mwsim/models/model_error.json, the error table of every law of bubbles against
the Surface Evolver cell sweep (docs/evolver/cells.json; mwsim.models.model_error.calibrate,
docs/model-error.md), and prints it: per law and geometry class, the estimate at each
calibration point (the bubble's largest f).

Usage: python docs/evolver/model_error.py
"""

import json
from pathlib import Path

from mwsim.models.model_error import TABLE, calibrate

DATA = Path(__file__).with_name("cells.json")


def main():
    table = calibrate(json.loads(DATA.read_text())["points"])
    TABLE.write_text(json.dumps(table, indent=1) + "\n")
    for law, classes in table["laws"].items():
        for name, cell in classes.items():
            pts = ", ".join(f"{f:.3g}: {100 * e:.1f} %"
                            for f, e in zip(cell["f_max"], cell["estimate"]))
            unsolved = f" ({cell['unsolved']} groups unsolved)" if cell["unsolved"] else ""
            print(f"{law:14s} {name:4s} {pts or '—'}{unsolved}")
    print(f"wrote {TABLE}")


if __name__ == "__main__":
    main()
