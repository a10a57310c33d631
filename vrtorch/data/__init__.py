"""Training data: eyes drawn from a population per sample, datasets of sharp
and aberrated image pairs rendered on the fly, and dataset jobs that write
them to disk (``vrtorch dataset JOB.yaml``)."""
from vrtorch.data.cameras import CameraSample, CameraSampler
from vrtorch.data.dataset import AberrationDataset, AberrationStream
from vrtorch.data.dataset_job import load_dataset_job, run_dataset
from vrtorch.data.eyes import EyeSample, EyeSampler, sample_seed

__all__ = ["AberrationDataset", "AberrationStream", "CameraSample", "CameraSampler", "EyeSample",
           "EyeSampler", "load_dataset_job", "run_dataset", "sample_seed"]
