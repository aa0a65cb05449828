"""Self-describing, versioned HDF5 datasets of demonstrations: layout, writer, reader, merge.

Reading a dataset needs only h5py and numpy; generation (``hdril.data.generate``) is the one
module here that drives the simulator.
"""

from hdril.data.reader import DemoArrays, DemoDataset, open_dataset, validate_dataset
from hdril.data.schema import FORMAT_VERSION, DatasetMeta

__all__ = [
    "FORMAT_VERSION",
    "DatasetMeta",
    "DemoArrays",
    "DemoDataset",
    "open_dataset",
    "validate_dataset",
]
