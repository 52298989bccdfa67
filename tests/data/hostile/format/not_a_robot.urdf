<?xml version="1.0"?>
<!-- expect: <html> | the root element is not <robot>: not a URDF file -->
<html><body>404 not found</body></html>
