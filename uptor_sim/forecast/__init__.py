"""Forecasting human motion: the motion transformation, UPTor, baselines, datasets, training and evaluation."""
