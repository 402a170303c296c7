%YAML:1.0
---
# ÿþ
image_width: 64
