"""Planning: the grasp NLP, contact forces, task sequences, timing."""
