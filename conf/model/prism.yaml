# The PRISM encoder (prism_rl.models.PrismEncoder): its sizes are the encoder: section of
# train_encoder.yaml, its Table 1 row the objective group (conf/objective/).
name: prism
row: ${objective.name}
label: ${objective.label}
