"""Layer 1, the paper's mathematics (Sections II-III, Appendix): numpy, scipy, sympy and toppra only;
no MuJoCo, viewer, cluster or file."""
