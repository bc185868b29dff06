# @package _global_
# Evaluate the weights the paper reports (no training), SAL and MaxEnt, on the fig2 protocol:
#   python evaluate.py -m experiment=fig2_paper_weights
#   python -m salnet.experiments.compare outputs/fig2_paper_weights/<time>
defaults:
  - override /env: gridworld

tags: [fig2, paper_weights]

hydra:
  sweep:
    dir: outputs/fig2_paper_weights/${now:%Y-%m-%d_%H-%M-%S.%f}_${salnet_id:}
  sweeper:
    params:
      weights: sal_paper,maxent_paper
