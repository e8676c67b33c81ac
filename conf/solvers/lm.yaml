# The Levenberg-Marquardt baseline in the run's solver mapping; its settings are conf/lm/.
lm: ${lm}
