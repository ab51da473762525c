//! Environments: the DeepMind Control Suite on MuJoCo (one file per domain,
//! as dm_control has) and the bandit of the paper's Fig. 3.
