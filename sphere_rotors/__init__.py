"""sphere_rotors."""
