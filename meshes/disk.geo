// Disk of radius R centred at (xc, yc), target edge length h (paper Sec. 3).
DefineConstant[ R = {0.3, Name "Parameters/R"}, xc = {0.5, Name "Parameters/xc"},
                yc = {0.5, Name "Parameters/yc"}, h = {0.02, Name "Parameters/h"} ];
SetFactory("OpenCASCADE");
Disk(1) = {xc, yc, 0, R};
Physical Surface("network", 1) = {1};
Mesh.CharacteristicLengthMin = h;
Mesh.CharacteristicLengthMax = h;
Mesh.Algorithm = 6;
