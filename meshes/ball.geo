// Ball of radius R centred at (xc, yc, zc), target edge length h: the 3-D radial test.
DefineConstant[ R = {0.3, Name "Parameters/R"}, xc = {0.5, Name "Parameters/xc"},
                yc = {0.5, Name "Parameters/yc"}, zc = {0.5, Name "Parameters/zc"},
                h = {0.1, Name "Parameters/h"} ];
SetFactory("OpenCASCADE");
Sphere(1) = {xc, yc, zc, R};
Physical Volume("network", 1) = {1};
Mesh.CharacteristicLengthMin = h;
Mesh.CharacteristicLengthMax = h;
