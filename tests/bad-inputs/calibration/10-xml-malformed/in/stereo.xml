<?xml version="1.0"?>
<opencv_storage>
<K1 type_id="opencv-matrix">
  <rows>3</rows>
