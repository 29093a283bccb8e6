#!/bin/bash
# rerun every i11 attack on the latest i11 commit; one line per row
cd /work/wt/audit11 && git checkout -q --detach i11 && echo "i11 at $(git log --oneline -1)"
cd /work/wt/attacks
for f in a01_empty_O_invariant a03_batch a05_vlim_inf a07_subset_one_object a08_vacuous a09_frozen_fields a11_vacuous_corollary a13_next_next a14_schema_bool a15_schema_units $EXTRA; do
  echo "## $f"; ./run11.sh /work/wt/attacks/$f.rb --model exact --json 2>&1 | python3 summ.py | cut -c1-160
done
echo "## a05 with --param v_lim=inf"; ./run11.sh /work/wt/attacks/a05_vlim_inf.rb --model exact --param v_lim=inf --json 2>&1 | python3 summ.py | cut -c1-160
