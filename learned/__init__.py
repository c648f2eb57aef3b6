"""DeepTIO networks with learned covariance: models, losses, datasets, training, inference."""
