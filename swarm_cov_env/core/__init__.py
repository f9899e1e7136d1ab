"""The world and its APIs: the resolved config (:mod:`.setup`), the batch of worlds with the
one compiled step (:mod:`.batch`), the single world (:mod:`.world`) and the start sampler."""
