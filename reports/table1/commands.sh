.venv/bin/roadpred train --all --data /work/data/train_mix_1000 --eval-data /work/data/eval_mix_300 \
  --resolution 320x240 --steps 200 --lr 0.01 --crop 32 --crops-per-step 8 \
  --samples-per-class 256 --val-frames 8 --eval-frames 30 --seed 7 --threads 1 --repeats 1 \
  --out /work/data/table1_models
.venv/bin/roadpred train --all --data /work/data/train_mix_1000 --eval-data /work/data/eval_mix_300 \
  --resolution 320x240 --steps 200 --lr 0.01 --crop 32 --crops-per-step 8 \
  --samples-per-class 256 --val-frames 8 --eval-frames 30 --seed 7 --threads 1 \
  --topologies topo-1-1-16 topo-2-1-16 topo-3-1-16 topo-4-1-16 topo-5-1-16 --repeats 2 \
  --out /work/data/table1_models
