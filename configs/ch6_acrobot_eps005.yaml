# Fig. 6.1 (b) at a small mask level (ours): eps = 0.05, so the masked policies' per-episode
# violation bound is 1 - (1 - eps/2H)^H = 0.0247 (H = 200), far below Meta SRL's pooled rate at
# eps = 0.5 (0.43-0.93): "masked <= bound < Meta SRL" can be shown or refuted here, which it
# cannot at eps = 0.5 (Meta SRL's rate is itself below eps there). Quick size: 40 tasks,
# 10 test tasks, 3 seeds, masked FTLPP, Meta SRL and masked FTML: about 6 min on 2 CPU cores.
experiment: ch6_acrobot
eps: 0.05
train_seeds: 3
K: 40
n_test: 10
final_steps: 10
methods: [masked_ftlpp, meta_srl, masked_ftml]
