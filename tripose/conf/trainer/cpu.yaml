_target_: lightning.Trainer
accelerator: cpu
devices: 1
# bf16-mixed (CPU autocast, ~1.6x faster, loss kept in fp32) where the CPU has AVX-512 or AMX;
# 32-true on AVX2-only CPUs, where bfloat16 is emulated and ~10x slower (tripose/run/config.py).
precision: ${tripose.cpu_precision:}
max_epochs: 20
log_every_n_steps: 10
check_val_every_n_epoch: 1
num_sanity_val_steps: 0
enable_model_summary: false
enable_progress_bar: true
default_root_dir: ${paths.output_dir}
