# Dynamic margin: m = angle(anchor, pusher) for the same object, else the constant `margin` (> pi).
_target_: tripose.losses.triplet.TripletPairLoss
kind: dynamic
margin: 4.0          # n, radians, must exceed pi
margin_scale: 0.01   # radians -> descriptor units; 1.0 collapses training (docs/design-decisions.md)
pair_weight: 1.0
