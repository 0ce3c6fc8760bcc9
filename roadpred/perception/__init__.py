"""Perception: the multi-scale CNN scene labeler of Limmer et al. (ITSC 2016).

:mod:`~roadpred.perception.network` holds the ``topo-{nl}-{nc}-{nf}`` topologies, the normalized
image pyramid and the patch-wise network; :mod:`~roadpred.perception.dense` applies the same weights
densely to whole images (overlapping pooling, fragmentation, defragmentation, upscaling).
"""
