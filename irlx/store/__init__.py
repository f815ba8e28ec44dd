"""The store: a folder of HDF5 files holding models, demo sets and policy libraries.

This package is the only code that imports h5py. Layout under the root (default
``./store``, else ``--store`` or ``IRLX_STORE``)::

    mdp/<name>.h5                 a model
    demos/<name>.h5               a demonstration set
    libraries/<mdp>/<name>.h5     a policy library of that model

``files`` holds the container (a checksum verified before HDF5 parses a byte), atomic
writes, locks and the refusals of the operating system; ``codec`` the typed, versioned
groups of format 2 and their validation; ``core`` the :class:`Store`; ``imports`` the
model files users bring and the npz exports. docs/store-format.md documents the format.
"""

from irlx.store.core import DEFAULT_STORE, NAME_RULE, STORE_ENV, Store, check_name
from irlx.store.files import FORMAT_VERSION
from irlx.store.imports import (
    output_path,
    read_model_file,
    read_policy_file,
    write_library_npz,
    write_model_npz,
    write_npz,
    write_output,
    write_policy_file,
)

__all__ = ["DEFAULT_STORE", "FORMAT_VERSION", "NAME_RULE", "STORE_ENV", "Store", "check_name", "output_path",
           "read_model_file", "read_policy_file", "write_library_npz", "write_model_npz", "write_npz", "write_output",
           "write_policy_file"]
