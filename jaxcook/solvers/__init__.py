"""Pure numerical algorithms on arrays, with no game knowledge: archetypal analysis (:mod:`.archetypal`), exact
projection onto a simplex of archetypes (:mod:`.simplex`), k-means, Davies-Bouldin, PCA and the exhaustive
clustering search (:mod:`.clustering`), t-SNE (:mod:`.tsne`), repeated-measures statistics (Friedman, JZS and
signed-rank Bayes factors, Holm: :mod:`.stats`). Nothing here imports the rest of jaxcook."""
