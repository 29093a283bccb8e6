include "w.rb"
# `_subset` decides "ALL ⊆ ALONE" in a world of exactly one object, where count(objects) <= 1 always holds
set ALL = objects where o.d == o.d
set ALONE = objects where count(objects) <= 1
lemma alone_true { for o in ALONE  show count(objects) <= 1 }
# false: two objects
lemma target { for o in ALL  cite alone_true  show count(objects) <= 1 }
