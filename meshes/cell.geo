// A disk network whose boundary carries exactly nb equally spaced nodes (the blebbing cell's
// cytoskeleton, paper Sec. 4.1: 267 boundary points), target interior edge length h.
DefineConstant[ R = {9.99, Name "Parameters/R"}, xc = {15, Name "Parameters/xc"},
                yc = {15, Name "Parameters/yc"}, nb = {267, Name "Parameters/nb"},
                h = {0.235, Name "Parameters/h"} ];
SetFactory("OpenCASCADE");
Disk(1) = {xc, yc, 0, R};
Transfinite Curve{:} = nb + 1;
Physical Surface("network", 1) = {1};
Mesh.CharacteristicLengthMin = h;
Mesh.CharacteristicLengthMax = h;
Mesh.Algorithm = 6;
