"""The ROS-free core: demonstrations, the database, recognition, DMPs, synthesis, model files."""

from hdb_collab.core.database import DatabaseConfig, HierarchicalDatabase, NotFittedError
from hdb_collab.core.demonstrations import Demonstration, DemonstrationError, state_vectors
from hdb_collab.core.dmp import DMP, DMPConfig
from hdb_collab.core.model_file import ModelFileError
from hdb_collab.core.recognition import (
    Recogniser,
    RecognitionConfig,
    RecognitionError,
    RecognitionResult,
)
from hdb_collab.core.synthesis import synthesise
from hdb_collab.core.trajectory import TimedPath, Trajectory

__all__ = [
    "DMP",
    "DMPConfig",
    "DatabaseConfig",
    "Demonstration",
    "DemonstrationError",
    "HierarchicalDatabase",
    "ModelFileError",
    "NotFittedError",
    "RecognitionConfig",
    "RecognitionError",
    "RecognitionResult",
    "Recogniser",
    "TimedPath",
    "Trajectory",
    "state_vectors",
    "synthesise",
]
