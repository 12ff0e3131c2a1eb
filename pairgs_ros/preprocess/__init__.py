"""``pairgs preprocess``: images to LangSplat language features (SAM masks + OpenCLIP features).

``views`` (the images: found, or rendered from the Gaussians), ``masks`` (SAM's automatic mask
generator, LangSplat's four levels), ``levels`` (masks, the filter chain, the second NMS,
painting, global ids), ``clip`` (mask crops, OpenCLIP image features), ``run`` (the driver).
The algorithm is ``shared/PREPROCESS.md``'s (LangSplat's preprocessing).
"""
