"""Collection: the sigma-mixture, datasets D^N_sigma, evaluation sets, grid probes, storage.

>>> from icwm_mj.collect import CollectSpec, collect_to, load_dataset
>>> from icwm_mj.experts import load_expert
>>> spec = CollectSpec("navigation", "train", sigma=0.5, transitions=315_700)
>>> ds = collect_to("data/collect/nav/train-sigma0.50.arrow", spec, load_expert("navigation"))
>>> ds = load_dataset("data/collect/nav/train-sigma0.50.arrow")    # verifies the sha256
>>> tr = ds.transitions()                 # icwm_mj.data.Transitions (s_t, a_t, s_t+1, episode)
>>> episodes, names = ds.pcmci_episodes() # [(T_e, N)] for icwm_mj.discovery.pcmciplus

CLI: ``python -m icwm_mj.collect --env ENV --profile smoke|paper|paper-high`` (see ``__main__``).
"""

from icwm_mj.collect.datasets import (
                                      EVAL_SIGMA,
                                      PROFILES,
                                      SIGMAS,
                                      CollectSpec,
                                      Profile,
                                      adversarial_start,
                                      collect,
                                      collect_to,
                                      eval_specs,
                                      train_specs,
)
from icwm_mj.collect.mixture import FixedActionOverride, SigmaMixture, UniformRandom
from icwm_mj.collect.probes import ProbeSpec, collect_probe, collect_probes
from icwm_mj.collect.quality import quality_row, quality_table
from icwm_mj.collect.rollout import rollout
from icwm_mj.collect.storage import Dataset, DatasetFileError, load_dataset, save_dataset

__all__ = ["EVAL_SIGMA", "PROFILES", "SIGMAS", "CollectSpec",
           "Profile", "adversarial_start", "collect", "collect_to", "eval_specs", "train_specs",
           "FixedActionOverride", "SigmaMixture", "UniformRandom", "ProbeSpec", "collect_probe", "collect_probes",
           "quality_row", "quality_table", "rollout", "Dataset", "DatasetFileError", "load_dataset", "save_dataset"]
