<?xml version="1.0"?>
<package format="2">
  <name>tcirl_drake_models</name>
  <version>0.1.0</version>
  <description>Models of the tcirl-drake workcell: a primitive-geometry ABB YuMi (IRB 14000)
    written from published joint numbers, the desk, parts, fasteners and human hands.</description>
  <maintainer email="dev@tcirl-drake.invalid">tcirl-drake developers</maintainer>
  <license>BSD-3-Clause</license>
</package>
