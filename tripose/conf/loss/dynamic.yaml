# Dynamic margin: m = angle(anchor, pusher) for the same object, else the constant `margin` (> pi).
_target_: tripose.losses.triplet.TripletPairLoss
kind: dynamic
margin: 4.0          # n, radians, must exceed pi
margin_scale: 0.1    # radians -> descriptor units; 0.01 barely trains, >= 0.3 worse (docs/design-decisions.md)
pair_weight: 1.0
