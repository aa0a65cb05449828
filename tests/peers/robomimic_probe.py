"""Run by ``.venv-robomimic/bin/python`` (robomimic 0.3, no hdril test deps): read an export with
robomimic's own loader and print what it saw as JSON, for the main venv's test to compare.

Kept a plain script, not a test module, because it runs in robomimic's interpreter, where
pytest and the main venv's packages are not installed.

Usage: robomimic_probe.py REPORT.json EXPORT.hdf5 SEQ_LENGTH PROBE [PROBE ...]
where each PROBE is ``<filter key>:<item index>`` (filter key ``all`` for no filter). The report
goes to a file, not stdout, which robomimic prints its own progress and warnings to.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import numpy as np
import robomimic.utils.file_utils as file_utils
import robomimic.utils.obs_utils as obs_utils
from robomimic.utils.dataset import SequenceDataset

OBS_KEYS = ("state", "joint_positions")
DATASET_KEYS = ("actions", "rewards", "dones")


def _plain(value: Any) -> Any:
    """JSON-able copy of robomimic's nested dicts of arrays."""
    if isinstance(value, dict):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    return value


def main(path: str, seq_length: int, probes: list[str]) -> dict[str, Any]:
    obs_utils.initialize_obs_utils_with_obs_specs({"obs": {"low_dim": list(OBS_KEYS), "rgb": []}})
    report: dict[str, Any] = {
        "shape_meta": _plain(
            file_utils.get_shape_metadata_from_dataset(path, all_obs_keys=list(OBS_KEYS))
        ),
        "env_meta": file_utils.get_env_metadata_from_dataset(path),
        "filters": {},
        "items": {},
    }
    datasets: dict[str, SequenceDataset] = {}
    for probe in probes:
        key, _, index = probe.partition(":")
        if key not in datasets:
            datasets[key] = SequenceDataset(
                hdf5_path=path,
                obs_keys=OBS_KEYS,
                dataset_keys=DATASET_KEYS,
                seq_length=seq_length,
                hdf5_cache_mode="low_dim",
                filter_by_attribute=None if key == "all" else key,
                load_next_obs=True,
            )
            report["filters"][key] = {"len": len(datasets[key]), "demos": datasets[key].demos}
        dataset = datasets[key]
        item = dataset[int(index)]
        demo = dataset._index_to_demo_id[int(index)]
        start = int(index) - dataset._demo_id_to_start_indices[demo]
        report["items"][probe] = {"demo": demo, "start": start, **_plain(item)}
    for dataset in datasets.values():
        dataset.close_and_delete_hdf5_handle()
    return report


if __name__ == "__main__":
    report_path, export_path, seq_length, *item_probes = sys.argv[1:]
    result = main(export_path, int(seq_length), item_probes)
    with open(report_path, "w") as stream:
        json.dump(result, stream)
