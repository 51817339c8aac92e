# Constant learning rate.
