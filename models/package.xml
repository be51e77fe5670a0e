<?xml version="1.0"?>
<package format="2">
  <name>closerange_models</name>
  <version>0.1.0</version>
  <description>Robot, human and prop models for closerange, built from published kinematics (DH tables) with plausible inertias.</description>
  <maintainer email="closerange@example.invalid">closerange</maintainer>
  <license>BSD-3-Clause</license>
</package>
