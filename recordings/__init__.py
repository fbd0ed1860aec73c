"""Dataset and run-log format: zarr v3 stores written sample by sample (layout in README.md)."""
from recordings.dataset import Dataset, open_dataset
from recordings.specs import ArraySpec, align_spec, insert_spec
from recordings.writer import DatasetWriter, metadata_differences

__all__ = ["ArraySpec", "Dataset", "DatasetWriter", "align_spec", "insert_spec", "metadata_differences", "open_dataset"]
