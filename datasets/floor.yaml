# A robot standing on the floor and nothing else (ident design --obstacles): the floor plane at
# z = 0 of the robot's base frame, 5 cm of clearance.
floor: 0.0
margin: 0.05
