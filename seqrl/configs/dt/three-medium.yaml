# DT on the medium datasets of Hopper, HalfCheetah and Walker2d at once (Gymnasium v5): the
# pretraining on the three environments of the "Exploration of Sequence Modeling for Reinforcement
# Learning" report (its section 6.3). One transformer body, each task's own state and action
# layers, a third of every batch each (seqrl.multi_env); each task evaluated at its paper targets.
base: base.yaml
name: dt-three-medium
data:
  datasets: [hopper-medium-v5, halfcheetah-medium-v5, walker2d-medium-v5]
