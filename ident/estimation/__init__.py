"""From processed logs to parameters: least squares, IRLS, physical consistency, uncertainty, the fit."""
