<?xml version="1.0" encoding="utf-8"?>
<!-- A tilted torus (genus one) on a floor under one point light: held out from the
     calibration of the mesh level (docs/results.md).
     A plain Mitsuba 3 scene; shadowcarve's additions are in torus.toml. -->
<scene version="3.0.0">
    <shape type="ply" id="torus">
        <string name="filename" value="meshes/torus.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.72, 0.68"/>
        </bsdf>
    </shape>
    <!-- Known receiver: a 20 x 20 floor at y = 0, normal +Y. -->
    <shape type="rectangle" id="floor">
        <transform name="to_world">
            <scale value="10"/>
            <rotate x="1" angle="-90"/>
        </transform>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.5, 0.5, 0.5"/>
        </bsdf>
    </shape>

    <emitter type="point" id="light">
        <point name="position" x="-1.2" y="2.8" z="1.6"/>
        <rgb name="intensity" value="40"/>
    </emitter>
</scene>
