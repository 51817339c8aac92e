# Static margin (Wohlhart & Lepetit): the same m for every triplet.
_target_: tripose.losses.triplet.TripletPairLoss
kind: static
margin: 0.01
margin_scale: 1.0
pair_weight: 1.0
