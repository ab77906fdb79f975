"""Writes the demonstrations of a dataset whose label is one of LABELS to a new dataset OUT.

usage: python scripts/dataset_subset.py SRC OUT 0.4,0.6
The episodes are copied unchanged (same arrays, same digests of their content); the manifest's
``extra`` keeps the source's and records ``subset_of`` and the labels kept.
"""

import sys

from vfil.data.dataset import open_dataset, save_dataset


def main() -> None:
    if len(sys.argv) != 4:
        raise SystemExit(__doc__)
    src, out = sys.argv[1], sys.argv[2]
    labels = {float(v) for v in sys.argv[3].split(",")}
    index = open_dataset(src)
    keep = [i for i in range(len(index)) if index[i].f_label_hz in labels]
    if not keep:
        raise SystemExit(f"{src} has no demonstration at {sorted(labels)} Hz")
    extra = dict(index.extra, frequencies_hz=sorted(labels), subset_of=str(src))
    save_dataset(out, [index.load(i) for i in keep], extra)
    print(f"{out}: {len(keep)} of {len(index)} demonstrations ({sorted(labels)} Hz)")


if __name__ == "__main__":
    main()
