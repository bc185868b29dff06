name: none
subdir: tensorboard
