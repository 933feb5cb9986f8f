"""Optical-flow backends behind one small interface (see `base`).

`make_backend(name, **options)` builds the backend of one record of
`sphstereo_ros.schema.BACKENDS`; importing this package does not import torch (the RAFT
modules load on demand).
"""
from .base import (FlowBackend, available_backends, backend_from_config, backend_options,
                   make_backend)

__all__ = ['FlowBackend', 'available_backends', 'backend_from_config', 'backend_options',
           'make_backend']
