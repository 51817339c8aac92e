_target_: lightning.Trainer
accelerator: cpu
devices: 1
precision: bf16-mixed   # CPU autocast: ~1.6x faster on AVX-512/AMX, loss kept in fp32
max_epochs: 20
log_every_n_steps: 10
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
enable_model_summary: false
enable_progress_bar: true
default_root_dir: ${paths.output_dir}
