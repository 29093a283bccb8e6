#!/bin/bash
# rerun every i12 attack on the latest i12 commit
cd /work/wt/audit12 && git checkout -q --detach i12 && echo "i12 at $(git log --oneline -1)"
cd /work/wt/attacks
L(){ printf "%-40s " "$*"; T=${T:-60} ./run12.sh "$@" 2>&1 | grep -v "^$" | head -2 | tr '\n' ' ' | cut -c1-230; echo; }
for f in n/window_nan n/window_half n/overflow n/rounding n/param_inf2 n/empty_min_diff n/zero_times_inf n/half_pow n/max_empty_inf h/big_num2; do L lint /work/wt/attacks/$f.rb; done  # the last five: fixed by 820aa6c (probe)
L score /work/wt/attacks/n/param_inf2.rb /work/wt/attacks/n/w1.npz --param L=inf
L score /work/wt/attacks/h/inf_only.rb /work/wt/attacks/h/w0.npz --json
L score /work/wt/attacks/h/pad.rb /work/wt/attacks/h/big.npz --backend reference
L score /work/wt/attacks/u/kmh.rb /work/wt/attacks/u/kmh.npz --json
L show /work/wt/attacks/s/kmh_show.rb
T=60 L lint /work/wt/attacks/h/od40narrow.rb
T=30 L show /work/wt/attacks/h/od40.rb
T=30 L score /work/wt/attacks/h/od40.rb /work/wt/attacks/h/w1.npz --backend reference
T=60 L lint /work/wt/attacks/h/nod10.rb
T=60 L lint /work/wt/attacks/h/bigcount.rb
