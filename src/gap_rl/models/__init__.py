"""Networks: frozen backbones, the spatial adapter and baseline poolers."""
