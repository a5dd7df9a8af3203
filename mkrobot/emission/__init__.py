"""From a model to the firmware C API: the exported kernels, the header and wrappers, the files."""
