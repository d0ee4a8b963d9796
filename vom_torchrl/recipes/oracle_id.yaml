# Oracle-id: NOM plus the one-hot id of the playing opponent, an upper bound for opponent models.
#   vom train --config recipes/oracle_id.yaml task=spread backend=mpe2 seed=1
base: nom.yaml            # every other setting, commented there
variant: oracle_id
