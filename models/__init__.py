"""Vehicle models for sqpmpc: the Falcon AUV of Shen & Shi (2020)."""
