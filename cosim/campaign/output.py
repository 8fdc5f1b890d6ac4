"""A campaign's output folder: ``campaign.json``, ``runs.parquet`` and ``envelope.png``, through :mod:`plant_fmu.files`.

The targets are checked before the campaign runs (:func:`campaign_targets`),
and written together at the end (:func:`write_campaign`): each is built
under a temporary name beside its target and moved into place only when all
three are built, so an interruption leaves no half-written output.  A new
folder gets the usual mode ``0777 & ~umask``, as every output folder of swreg.
"""

import json
from pathlib import Path

import numpy as np

from plant_fmu.errors import SpecTypeError
from plant_fmu.files import check_targets, staged

__all__ = ["CAMPAIGN_FILES", "campaign_targets", "write_campaign"]

CAMPAIGN_FILES = ("campaign.json", "runs.parquet", "envelope.png")


def campaign_targets(out, force=False):
    """The three files of a campaign in folder ``out``, checked (writable, not there yet unless ``force``)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        from plant_fmu.errors import OutputError

        raise OutputError(f"{out} exists and is not a folder")
    return check_targets([out / name for name in CAMPAIGN_FILES], force, create_parents=True)


def write_campaign(result, out, force=False, sampling_time=None):
    """Write ``campaign.json``, ``runs.parquet`` and ``envelope.png`` into ``out``, all or nothing.

    Returns
    -------
    dict
        File name -> path.
    """
    from cosim.plots import plot_envelope

    targets = campaign_targets(out, force)
    h = sampling_time if sampling_time is not None else result.config["sampling_time_s"]
    with staged(targets, force=force) as stage:
        json_path, parquet_path, png_path = (stage[t] for t in targets)
        json_path.write_text(json.dumps(result.to_dict(), indent=1, default=_json_default))
        _write_parquet(result, parquet_path)
        plot_envelope(result, png_path, sampling_time=h)
    return dict(zip(CAMPAIGN_FILES, targets))


def _json_default(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    raise SpecTypeError(f"{type(obj).__name__} is not JSON serializable")  # a TypeError, as json expects


def _write_parquet(result, path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = dict(result.columns)
    with np.errstate(divide="ignore", invalid="ignore"):
        cols["x_growth"] = np.where(cols["x_norm_initial"] > 0, cols["x_norm_peak"] / cols["x_norm_initial"], np.nan)
    table = pa.table(cols)
    meta = {"swreg.campaign": json.dumps({k: result.config[k] for k in ("runs", "samples", "seed", "block_runs",
                                                                        "tol", "spec_sha256", "design_sha256")})}
    pq.write_table(table.replace_schema_metadata(meta), path, row_group_size=1 << 20)
