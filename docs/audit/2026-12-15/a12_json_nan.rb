include "../audit11/rules/paper.rb"
lemma nan_in_replay { for o in O  assume o.a_brake == 0 [m/s^2] and o.v == 0 [m/s] and o.vehicle  show ego.v > 1000 [m/s] }
