include "w.rb"
# false: the other members' gaps are not 0
lemma others { for o in O  assume o.d == 0 [m]  show sum(p.d for p in O) == 0 [m] }
lemma others_all { for o in O  assume o.d == 0 [m]  show all(p.d == 0 [m] for p in O) }
lemma others_named { for p in O  assume p.d == 0 [m]  show all(o.d == 0 [m] for o in O) }
lemma others_le { for o in O  assume o.d <= 0 [m]  show sum(p.d for p in O) <= 0 [m] }
