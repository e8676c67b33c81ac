# UFKNN (Algorithm 1) in the run's solver mapping; its settings are conf/ufknn/.
ufknn: ${ufknn}
