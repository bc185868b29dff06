"""Planning in structured MDPs (Boularias, Kroemer & Peters 2012, section 3.6).

Algorithm 2 of the paper reduces finite-horizon planning to a sequence of MAP
inference problems in a Potts Markov random field; :mod:`salnet.planning.mrf`
holds that inference layer.
"""
